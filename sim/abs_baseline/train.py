"""Trains the ABS baseline for the disc: the agile policy (PPO), then its reach-avoid network.

1. ``train_policy``: Stable-Baselines3's PPO on ``AgileDiscEnv`` copies in worker processes; the
   learning curve (windowed success, collision and return over the last episodes) goes to
   ``curves.csv``. The deterministic policy (the Gaussian's mean, clipped) is exported to
   ``agile.onnx`` and checked against torch.
2. ``collect``: rollouts of the exported policy, each decision's twist replaced by a uniform one
   with probability ``explore``, so the network sees twists the policy would not pick.
3. ``fit_reach_avoid``: Q(o, u), the discounted reach-avoid value of holding twist u for one
   decision and following the agile policy after (the policy-conditioned value of ABS), by fitted
   Q iteration on the rollouts. With g the decision's least clearance (m, clipped to
   [``-margin_cap``, ``margin_cap``]): Q = (1 - gamma) g + gamma min(g, Q(o', pi(o'))), Q = g at a
   goal, min(g, 0) at a collision. Reaching the goal ends the episode, so it is safe from there;
   unlike ABS's value, not reaching it costs nothing (docs/abs.md says why). Exported to
   ``reach_avoid.onnx``.

Every file is written whole or not at all; a rerun into the same folder skips the stages whose
files are there, if the folder's ``settings.json`` matches this run's.
"""

from __future__ import annotations

import csv
import json
import time
import warnings
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from torch import nn
from tqdm import tqdm

from ocr_vn.utils import atomic_write, atomic_write_text
from sim.abs_baseline.env import AgileDiscEnv, Reward
from sim.abs_baseline.features import FEATURES
from sim.abs_baseline.runtime import POLICY_FILE, REACH_AVOID_FILE

CURVE_FIELDS = ("timesteps", "episodes", "seconds", "success", "collision", "timeout", "return")


def make_envs(cfg: Mapping[str, Any], count: int, first_trial: int = 0) -> VecEnv:
    """``count`` environments over interleaved training scenes, in worker processes when
    ``cfg['workers'] > 1``."""
    reward = Reward(**cfg["reward"])

    def make(i: int):
        return lambda: AgileDiscEnv(
            scene_seed=cfg["scene_seed"], first_trial=first_trial + i, stride=count,
            timeout=cfg["timeout"], reward=reward,
        )  # fmt: skip

    makers = [make(i) for i in range(count)]
    return SubprocVecEnv(makers, start_method="fork") if cfg["workers"] > 1 else DummyVecEnv(makers)


class Curve(BaseCallback):
    """Records the windowed outcome rates and return of the last ``window`` episodes every
    rollout, and moves a progress bar."""

    def __init__(self, total: int, window: int = 200):
        super().__init__()
        self.total, self.outcomes, self.returns = total, deque(maxlen=window), deque(maxlen=window)
        self.rows: list[dict[str, float]] = []
        self.episodes, self._running = 0, None

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        self._bar = tqdm(total=self.total, desc="ABS-Agile PPO", unit="step", dynamic_ncols=True)
        self._running = np.zeros(self.training_env.num_envs)

    def _on_step(self) -> bool:
        self._running += self.locals["rewards"]
        for i, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"], strict=True)):
            if done:
                self.outcomes.append(info.get("outcome", "timeout"))
                self.returns.append(self._running[i])
                self._running[i] = 0.0
                self.episodes += 1
        self._bar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self) -> None:
        if not self.outcomes:
            return
        outcomes = list(self.outcomes)
        row = {
            "timesteps": self.num_timesteps,
            "episodes": self.episodes,
            "seconds": round(time.perf_counter() - self._start, 1),
            **{name: outcomes.count(name) / len(outcomes) for name in ("success", "collision", "timeout")},
            "return": float(np.mean(self.returns)),
        }
        self.rows.append(row)
        self._bar.set_postfix(success=f"{row['success']:.2f}", collision=f"{row['collision']:.2f}")

    def _on_training_end(self) -> None:
        self._bar.close()


class DeterministicActor(nn.Module):
    """The PPO policy's mean action, clipped to [-1, 1]: (B, FEATURES) -> (B, 2)."""

    def __init__(self, model: PPO):
        super().__init__()
        self.latent, self.head = model.policy.mlp_extractor.policy_net, model.policy.action_net

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return torch.clamp(self.head(self.latent(observation)), -1.0, 1.0)


class ReachAvoidNet(nn.Module):
    """Q(o, u): (B, FEATURES) observations and (B, 2) actions in [-1, 1]^2 -> (B,) m."""

    def __init__(self, width: int, depth: int):
        super().__init__()
        layers, size = [], FEATURES + 2
        for _ in range(depth):
            layers += [nn.Linear(size, width), nn.Tanh()]
            size = width
        self.body = nn.Sequential(*layers, nn.Linear(size, 1))

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.body(torch.cat([observation, action], dim=-1)).squeeze(-1)


def export(module: nn.Module, path: Path, inputs: dict[str, tuple[int, ...]], output: str) -> None:
    """Writes ``module`` as ONNX (a dynamic batch axis) and checks ONNX Runtime against torch."""
    examples = tuple(torch.rand(8, *shape) * 2 - 1 for shape in inputs.values())
    axes = {name: {0: "batch"} for name in (*inputs, output)}

    def write(tmp: Path) -> None:
        with warnings.catch_warnings():
            # the TorchScript-based exporter warns that it is deprecated; it needs no extra packages
            warnings.simplefilter("ignore")
            torch.onnx.export(
                module.eval(), examples, str(tmp), input_names=list(inputs), output_names=[output],
                dynamic_axes=axes, opset_version=17, dynamo=False, external_data=False,
            )  # fmt: skip

    atomic_write(path, write)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {name: x.numpy() for name, x in zip(inputs, examples, strict=True)})[0]
    with torch.no_grad():
        want = module(*examples).numpy()
    if not np.allclose(got, want, atol=1e-5):
        raise RuntimeError(f"{path}: ONNX Runtime differs from torch by {np.abs(got - want).max():.2e}")


def train_policy(cfg: Mapping[str, Any], folder: Path) -> dict[str, Any]:
    """PPO (``cfg['ppo']``) for ``cfg['timesteps']`` decisions; writes ``agile.onnx`` and ``curves.csv``."""
    ppo = dict(cfg["ppo"])
    net = list(ppo.pop("net"))
    envs = make_envs(cfg, cfg["envs"])
    model = PPO(
        "MlpPolicy", envs, seed=cfg["seed"], device="cpu", verbose=0,
        policy_kwargs={"net_arch": {"pi": net, "vf": net}, "activation_fn": nn.Tanh}, **ppo,
    )  # fmt: skip
    curve = Curve(cfg["timesteps"])
    start = time.perf_counter()
    model.learn(cfg["timesteps"], callback=curve)
    seconds = time.perf_counter() - start
    envs.close()
    export(DeterministicActor(model), folder / POLICY_FILE, {"observation": (FEATURES,)}, "action")
    write_rows(folder / "curves.csv", curve.rows, CURVE_FIELDS)
    last = curve.rows[-1] if curve.rows else {}
    return {"seconds": round(seconds, 1), "timesteps": model.num_timesteps, "episodes": curve.episodes, **{
        f"final_{k}": last.get(k) for k in ("success", "collision", "timeout")}}  # fmt: skip


def write_rows(path: Path, rows: list[dict[str, Any]], fields: tuple[str, ...]) -> None:
    """``rows`` as CSV at ``path``, atomically."""

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(fields))
            writer.writeheader()
            writer.writerows(rows)

    atomic_write(path, write)


def collect(cfg: Mapping[str, Any], policy: Path) -> dict[str, np.ndarray]:
    """Rollouts of the exported policy over ``cfg['reach_avoid']['episodes']`` scenes that the
    PPO run did not draw: per decision the observation, the action held, the least clearance,
    the next observation, the policy's action there, and whether the episode ended there (a goal
    or a collision)."""
    settings = cfg["reach_avoid"]
    session = ort.InferenceSession(str(policy), providers=["CPUExecutionProvider"])
    act = lambda o: session.run(None, {"observation": o.astype(np.float32)})[0]  # noqa: E731
    envs = make_envs(cfg, cfg["envs"], first_trial=10**6)  # past any scene the PPO run drew
    rng = np.random.default_rng([cfg["seed"], 1])
    keys = ("observation", "action", "clearance", "next_observation", "terminal", "collision")
    rows: dict[str, list] = {k: [] for k in keys}
    observation, episodes = envs.reset(), 0
    with tqdm(total=settings["episodes"], desc="reach-avoid rollouts", unit="episode") as bar:
        while episodes < settings["episodes"]:
            action = act(observation)
            explore = rng.random(len(action)) < settings["explore"]
            action[explore] = rng.uniform(-1.0, 1.0, (int(explore.sum()), 2))
            following, _, dones, infos = envs.step(action)
            for i, info in enumerate(infos):
                outcome = info.get("outcome")
                rows["observation"].append(observation[i])
                rows["action"].append(action[i])
                rows["clearance"].append(info["clearance"])
                # an ended episode's next observation is the new episode's: SB3 keeps the last one
                rows["next_observation"].append(info["terminal_observation"] if dones[i] else following[i])
                rows["terminal"].append(outcome in ("success", "collision"))
                rows["collision"].append(outcome == "collision")
                if dones[i]:
                    episodes += 1
                    bar.update()
            observation = following
    envs.close()
    data = {
        k: np.asarray(v, dtype=np.float32 if k not in ("terminal", "collision") else bool)
        for k, v in rows.items()
    }
    data["next_action"] = act(data["next_observation"])
    return data


def fit_reach_avoid(cfg: Mapping[str, Any], data: dict[str, np.ndarray]) -> tuple[ReachAvoidNet, list[dict]]:
    """Fitted Q iteration of the reach-avoid value (see the module) on ``collect``'s data."""
    settings = cfg["reach_avoid"]
    torch.manual_seed(cfg["seed"])
    net = ReachAvoidNet(settings["width"], settings["depth"])
    optimizer = torch.optim.Adam(net.parameters(), lr=settings["learning_rate"])
    tensors = {k: torch.as_tensor(v) for k, v in data.items()}
    cap, gamma = settings["margin_cap"], settings["gamma"]
    margin = tensors["clearance"].clamp(-cap, cap)
    terminal_value = torch.where(tensors["collision"], margin.clamp(max=0.0), margin)
    count, history = len(margin), []
    for iteration in tqdm(range(settings["iterations"]), desc="reach-avoid fit", unit="iteration"):
        with torch.no_grad():
            following = net(tensors["next_observation"], tensors["next_action"]) if iteration else margin
            backed = (1 - gamma) * margin + gamma * torch.minimum(margin, following)
            target = torch.where(tensors["terminal"], terminal_value, backed)
        for _ in range(settings["epochs"]):
            order, losses = torch.randperm(count), []
            for batch in order.split(settings["batch_size"]):
                loss = nn.functional.mse_loss(
                    net(tensors["observation"][batch], tensors["action"][batch]), target[batch]
                )
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                losses.append(loss.item())
        history.append({"iteration": iteration, "loss": float(np.mean(losses))})
    return net, history


def run(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """All three stages into ``cfg['output_dir']`` (resumable, see the module); returns the summary."""
    folder = Path(cfg["output_dir"])
    folder.mkdir(parents=True, exist_ok=True)
    settings = {k: v for k, v in cfg.items() if k != "output_dir"}
    stored = folder / "settings.json"
    if stored.is_file() and json.loads(stored.read_text()) != settings:
        raise ValueError(
            f"{folder} holds an ABS run of other settings ({stored}); choose another abs.output_dir"
        )
    atomic_write_text(stored, json.dumps(settings, indent=2))
    torch.set_num_threads(max(1, int(cfg["threads"])))
    summary_path = folder / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    if not (folder / POLICY_FILE).is_file():
        summary["policy"] = train_policy(cfg, folder)
        atomic_write_text(summary_path, json.dumps(summary, indent=2))
    if not (folder / REACH_AVOID_FILE).is_file():
        start = time.perf_counter()
        data = collect(cfg, folder / POLICY_FILE)
        net, history = fit_reach_avoid(cfg, data)
        export(net, folder / REACH_AVOID_FILE, {"observation": (FEATURES,), "action": (2,)}, "value")
        write_rows(folder / "reach_avoid_fit.csv", history, ("iteration", "loss"))
        summary["reach_avoid"] = {
            "seconds": round(time.perf_counter() - start, 1), "decisions": int(len(data["action"])),
            "collisions": int(data["collision"].sum()), "final_loss": history[-1]["loss"],
        }  # fmt: skip
        atomic_write_text(summary_path, json.dumps(summary, indent=2))
    return summary
