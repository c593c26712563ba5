"""Trains the ABS baseline for the disc: the agile policy (PPO), then its reach-avoid network.

1. ``train_policy``: Stable-Baselines3's PPO on ``AgileDiscEnv`` copies in worker processes; the
   learning curve (windowed success, collision and return over the last episodes) goes to
   ``curves.csv``. The deterministic policy (the Gaussian's mean, clipped) is exported to
   ``agile.onnx`` and checked against torch.
2. ``collect``: rollouts of the exported policy in which, now and then, a uniform twist is held
   for ``hold`` decisions (0.5 s) before the policy drives again.
3. ``fit_reach_avoid``: Q(o, u), the discounted reach-avoid value of holding twist u from
   observation o and following the agile policy after (ABS's policy-conditioned value, with the
   twist as an input for the recovery search), regressed on the rollouts' values
   (``reach_avoid_labels``: the least clearance ahead, discounted; reaching the goal ends the
   episode, so it is safe from there; unlike ABS's value, not reaching it costs nothing:
   docs/abs.md says why). Exported to ``reach_avoid.onnx``.

Every file is written whole or not at all. A rerun into the same folder skips the stages whose
files are there: the policy's if the folder's ``settings.json`` holds this run's settings but
``reach_avoid``, the reach-avoid network's if it holds these too (else that stage runs again).
"""

from __future__ import annotations

import json
import time
import warnings
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import stable_baselines3 as sb3
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from torch import nn
from tqdm import tqdm

from ocr_vn.utils import atomic_write, atomic_write_text, check_integer
from sim.abs_baseline.env import AgileDiscEnv, Reward
from sim.abs_baseline.features import FEATURES
from sim.abs_baseline.runtime import POLICY_FILE, REACH_AVOID_FILE
from sim.benchmark.results import write_csv

CURVE_FIELDS = ("timesteps", "episodes", "seconds", "success", "collision", "timeout", "return")


def make_envs(cfg: Mapping[str, Any], count: int, first_trial: int = 0) -> VecEnv:
    """``count`` environments over interleaved training scenes, each in a worker process of its
    own where ``cfg['subprocesses']``, else all in this one."""
    reward = Reward(**cfg["reward"])

    def make(i: int):
        return lambda: AgileDiscEnv(
            scene_seed=cfg["scene_seed"], first_trial=first_trial + i, stride=count,
            timeout=cfg["timeout"], reward=reward,
        )  # fmt: skip

    makers = [make(i) for i in range(count)]
    return SubprocVecEnv(makers, start_method="fork") if cfg["subprocesses"] else DummyVecEnv(makers)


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

    def __init__(self, model: sb3.PPO):
        super().__init__()
        self.latent, self.head = model.policy.mlp_extractor.policy_net, model.policy.action_net

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """The action (B, 2) of observations (B, FEATURES)."""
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
        """Q (B,) m of observations (B, FEATURES) and actions (B, 2)."""
        return self.body(torch.cat([observation, action], dim=-1)).squeeze(-1)


def export(module: nn.Module, path: Path, inputs: dict[str, tuple[int, ...]], output: str) -> None:
    """Writes ``module`` as ONNX (a dynamic batch axis), renamed into place only once ONNX Runtime
    agrees with torch on it."""
    examples = tuple(torch.rand(8, *shape) * 2 - 1 for shape in inputs.values())
    axes = {name: {0: "batch"} for name in (*inputs, output)}
    with torch.no_grad():
        want = module.eval()(*examples).numpy()

    def write(tmp: Path) -> None:
        with warnings.catch_warnings():
            # the TorchScript-based exporter warns that it is deprecated; it needs no extra packages
            warnings.simplefilter("ignore")
            torch.onnx.export(
                module, examples, str(tmp), input_names=list(inputs), output_names=[output],
                dynamic_axes=axes, opset_version=17, dynamo=False, external_data=False,
            )  # fmt: skip
        session = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
        got = session.run(None, {name: x.numpy() for name, x in zip(inputs, examples, strict=True)})[0]
        if not np.allclose(got, want, atol=1e-5):
            raise RuntimeError(f"{path}: ONNX Runtime differs from torch by {np.abs(got - want).max():.2e}")

    atomic_write(path, write)


def train_policy(cfg: Mapping[str, Any], folder: Path) -> dict[str, Any]:
    """PPO (``cfg['ppo']``) for ``cfg['timesteps']`` decisions; writes ``agile.onnx`` and ``curves.csv``."""
    ppo = dict(cfg["ppo"])
    net = list(ppo.pop("net"))
    envs = make_envs(cfg, cfg["envs"])
    model = sb3.PPO(
        "MlpPolicy", envs, seed=cfg["seed"], device="cpu", verbose=0,
        policy_kwargs={"net_arch": {"pi": net, "vf": net}, "activation_fn": nn.Tanh}, **ppo,
    )  # fmt: skip
    curve = Curve(cfg["timesteps"])
    start = time.perf_counter()
    model.learn(cfg["timesteps"], callback=curve)
    seconds = time.perf_counter() - start
    envs.close()
    write_csv(folder / "curves.csv", curve.rows, CURVE_FIELDS)
    # the policy's file last: a rerun takes it for the stage's end
    export(DeterministicActor(model), folder / POLICY_FILE, {"observation": (FEATURES,)}, "action")
    last = curve.rows[-1] if curve.rows else {}
    return {"seconds": round(seconds, 1), "timesteps": model.num_timesteps, "episodes": curve.episodes, **{
        f"final_{k}": last.get(k) for k in ("success", "collision", "timeout")}}  # fmt: skip


def reach_avoid_labels(clearance: np.ndarray, outcome: str, gamma: float, cap: float) -> np.ndarray:
    """The discounted reach-avoid value (T,) of one episode's decisions, backwards from its end.

    With g (T,) each decision's least clearance (m) clipped to [-cap, cap]: V_t = (1 - gamma) g_t +
    gamma min(g_t, V_{t+1}); at the end V = g (a goal: safe from there; a timeout: cut short), or
    min(g, 0) after a collision. Each V_t is at most g_t: a value never exceeds the clearance now.
    """
    margin = np.clip(np.asarray(clearance, dtype=float), -cap, cap)
    values = np.empty_like(margin)
    values[-1] = min(margin[-1], 0.0) if outcome == "collision" else margin[-1]
    for t in range(len(margin) - 2, -1, -1):
        values[t] = (1 - gamma) * margin[t] + gamma * min(margin[t], values[t + 1])
    return values


def collect(cfg: Mapping[str, Any], policy: Path) -> dict[str, np.ndarray]:
    """Rollouts of the exported policy over ``cfg['reach_avoid']['episodes']`` scenes that the PPO
    run did not draw, with held twists: at a decision outside a hold and its cooldown, with
    probability ``start``, a uniform twist is held for ``hold`` decisions, then the policy drives
    again for at least ``cooldown`` decisions. Each episode's values come from
    ``reach_avoid_labels``; the samples are the holds' first decisions (the observation, the held
    twist) and the policy's decisions with no hold in the next ``cooldown`` ones (the observation,
    the policy's twist), so a sample's value is that of holding its twist and then following the
    policy. Returns the samples' ``observation``, ``action``, ``value``, ``held`` (bool) and
    ``episode`` (its index, for a split by episode)."""
    settings = cfg["reach_avoid"]
    session = ort.InferenceSession(str(policy), providers=["CPUExecutionProvider"])
    envs = make_envs(cfg, cfg["envs"], first_trial=10**6)  # past any scene the PPO run drew
    count, rng = envs.num_envs, np.random.default_rng([cfg["seed"], 1])
    hold, cooldown = settings["hold"], settings["cooldown"]
    holding, resting, held = np.zeros(count, int), np.zeros(count, int), np.zeros((count, 2), np.float32)
    episodes = [{"observation": [], "action": [], "clearance": [], "start": []} for _ in range(count)]
    samples: dict[str, list] = {k: [] for k in ("observation", "action", "value", "held", "episode")}
    observation, done_episodes = envs.reset(), 0
    with tqdm(total=settings["episodes"], desc="reach-avoid rollouts", unit="episode") as bar:
        while done_episodes < settings["episodes"]:
            action = session.run(None, {"observation": observation.astype(np.float32)})[0]
            start = (holding == 0) & (resting == 0) & (rng.random(count) < settings["start"])
            held[start] = rng.uniform(-1.0, 1.0, (int(start.sum()), 2))
            holding[start], resting[start] = hold, hold + cooldown
            action = np.where((holding > 0)[:, None], held, action)
            following, _, dones, infos = envs.step(action)
            for i, info in enumerate(infos):
                record = episodes[i]
                for key, value in (("observation", observation[i]), ("action", action[i]),
                                   ("clearance", info["clearance"]), ("start", start[i])):  # fmt: skip
                    record[key].append(value)
                if dones[i]:
                    _add_samples(samples, record, info["outcome"], done_episodes, settings)
                    episodes[i] = {k: [] for k in record}
                    holding[i] = resting[i] = 0
                    done_episodes += 1
                    bar.update()
            holding, resting = np.maximum(holding - 1, 0), np.maximum(resting - 1, 0)
            observation = following
    envs.close()
    return {k: np.asarray(v, dtype=bool if k == "held" else np.int64 if k == "episode" else np.float32)
            for k, v in samples.items()}  # fmt: skip


def _add_samples(
    samples: dict[str, list], record: dict[str, list], outcome: str, index: int, settings
) -> None:
    """One finished episode's samples (see ``collect``)."""
    values = reach_avoid_labels(
        np.array(record["clearance"]), outcome, settings["gamma"], settings["margin_cap"]
    )
    starts = set(np.flatnonzero(record["start"]).tolist())
    busy = np.zeros(len(values), bool)  # decisions in a hold or with a hold in the next cooldown ones
    for t in starts:
        busy[max(0, t - settings["cooldown"]) : t + settings["hold"]] = True
    for t in range(len(values)):
        if t in starts or not busy[t]:
            samples["observation"].append(record["observation"][t])
            samples["action"].append(record["action"][t])
            samples["value"].append(values[t])
            samples["held"].append(bool(t in starts))
            samples["episode"].append(index)


def fit_reach_avoid(cfg: Mapping[str, Any], data: dict[str, np.ndarray]) -> tuple[ReachAvoidNet, list[dict]]:
    """Regression of Q(o, u) on ``collect``'s values; every ``validation``-th episode is held out of
    the fit, and each epoch's validation error is recorded (all samples, and the holds alone)."""
    settings = cfg["reach_avoid"]
    torch.manual_seed(cfg["seed"])
    net = ReachAvoidNet(settings["width"], settings["depth"])
    optimizer = torch.optim.Adam(net.parameters(), lr=settings["learning_rate"])
    tensors = {k: torch.as_tensor(v) for k, v in data.items()}
    validation = tensors["episode"] % settings["validation"] == 0
    train = torch.nonzero(~validation).squeeze(1)
    held_out = torch.nonzero(validation).squeeze(1)
    history = []
    for epoch in tqdm(range(settings["epochs"]), desc="reach-avoid fit", unit="epoch"):
        net.train()
        losses = []
        for batch in train[torch.randperm(len(train))].split(settings["batch_size"]):
            loss = nn.functional.mse_loss(
                net(tensors["observation"][batch], tensors["action"][batch]), tensors["value"][batch]
            )
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
        with torch.no_grad():
            error = (
                net(tensors["observation"][held_out], tensors["action"][held_out])
                - tensors["value"][held_out]
            )
            holds = tensors["held"][held_out]
        history.append({
            "epoch": epoch, "train_mse": float(np.mean(losses)),
            "validation_mse": float(error.square().mean()),
            "validation_mse_holds": float(error[holds].square().mean()) if holds.any() else None,
        })  # fmt: skip
    return net, history


def check_settings(cfg: Mapping[str, Any]) -> None:
    """A ValueError naming the first setting out of its range, before any work starts."""
    reach = cfg["reach_avoid"]
    for name, value, least in (
        ("abs.envs", cfg["envs"], 1), ("abs.timesteps", cfg["timesteps"], 1),
        ("abs.reach_avoid.episodes", reach["episodes"], 1), ("abs.reach_avoid.hold", reach["hold"], 1),
        ("abs.reach_avoid.cooldown", reach["cooldown"], 0), ("abs.reach_avoid.epochs", reach["epochs"], 1),
        ("abs.reach_avoid.validation", reach["validation"], 2),
    ):  # fmt: skip
        check_integer(name, value, least)
    for name, value, ok, expected in (
        ("abs.timeout", cfg["timeout"], cfg["timeout"] > 0, "a time > 0 in s"),
        ("abs.reach_avoid.start", reach["start"], 0 <= reach["start"] <= 1, "a probability in [0, 1]"),
        ("abs.reach_avoid.gamma", reach["gamma"], 0 < reach["gamma"] < 1, "a discount in (0, 1)"),
        ("abs.reach_avoid.margin_cap", reach["margin_cap"], reach["margin_cap"] > 0, "a clearance > 0 in m"),
    ):
        if not ok:
            raise ValueError(f"{name} must be {expected}, got {value!r}")


def run(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """All three stages into ``cfg['output_dir']`` (resumable, see the module); returns the summary."""
    check_settings(cfg)
    folder = Path(cfg["output_dir"])
    folder.mkdir(parents=True, exist_ok=True)
    policy = {k: v for k, v in cfg.items() if k not in ("output_dir", "reach_avoid")}
    settings = {"policy": policy, "reach_avoid": dict(cfg["reach_avoid"])}
    stored_path = folder / "settings.json"
    stored = json.loads(stored_path.read_text()) if stored_path.is_file() else None
    if stored is not None and stored.get("policy") != policy:
        raise ValueError(
            f"{folder} holds an ABS policy of other settings ({stored_path}); choose another abs.output_dir"
        )
    if stored is not None and stored.get("reach_avoid") != settings["reach_avoid"]:
        (folder / REACH_AVOID_FILE).unlink(missing_ok=True)  # its settings changed: fitted again
    atomic_write_text(stored_path, json.dumps(settings, indent=2))
    torch.set_num_threads(max(1, int(cfg["threads"])))
    summary_path = folder / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    if not (folder / POLICY_FILE).is_file():
        (folder / REACH_AVOID_FILE).unlink(missing_ok=True)  # a value of another policy
        summary["policy"] = train_policy(cfg, folder)
        atomic_write_text(summary_path, json.dumps(summary, indent=2))
    if not (folder / REACH_AVOID_FILE).is_file():
        start = time.perf_counter()
        data = collect(cfg, folder / POLICY_FILE)
        net, history = fit_reach_avoid(cfg, data)
        write_csv(folder / "reach_avoid_fit.csv", history, tuple(history[0]))
        export(net, folder / REACH_AVOID_FILE, {"observation": (FEATURES,), "action": (2,)}, "value")
        summary["reach_avoid"] = {
            "seconds": round(time.perf_counter() - start, 1), "samples": int(len(data["action"])),
            "holds": int(data["held"].sum()), **{k: history[-1][k] for k in tuple(history[0])[1:]},
        }  # fmt: skip
        atomic_write_text(summary_path, json.dumps(summary, indent=2))
    return summary
