"""train.py and the LightningModule on experiment=smoke: configs, fitting, validation, resume."""

from __future__ import annotations

import json
import logging
import math
import subprocess
import sys
import warnings
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from torch.utils.data import DataLoader

from data.datamodule import collate
from data.pairs import PairSampler, PreparedEnvironment, SamplingSpec
from data.store import GridStore
from ocr_vn.checkpoint import load_network
from ocr_vn.module import OCRVNModule, native_bf16
from ocr_vn.runtime import ValueFunction
from ocr_vn.siren import OCRValueNetwork, network_kwargs
from train import _LITLOGGER_TIP, _without_anonymous, quiet_dependencies, train

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"


def smoke_train(compose_config, grids: Path, run: Path, *overrides: str):
    return compose_config(
        "train",
        [
            "experiment=smoke",
            f"paths.grids={grids}",
            f"paths.model={run}/model",
            f"paths.output_dir={run}/run",
            "logger=csv",
            *overrides,
        ],
    )


def real_batch(grids: Path, states: int = 50) -> dict[str, torch.Tensor]:
    store = GridStore(grids / "train")
    sampler = PairSampler(
        store.spec.grid, 0.3, SamplingSpec(origins_per_environment=4, states_per_origin=states)
    )
    environment = PreparedEnvironment.from_grid(store.load(0), store.spec.grid)
    return collate([sampler.sample(environment, np.random.default_rng(0))])


@pytest.mark.parametrize(
    "override",
    [
        "logger=wandb",
        "logger=csv",
        "logger=tensorboard",
        "trainer=default",
        "trainer=cpu",
        "trainer=ddp",
        "model=siren",
    ],
)
def test_every_config_group_instantiates(
    compose_config, pair_grids: Path, tmp_path: Path, override: str
) -> None:
    cfg = smoke_train(compose_config, pair_grids, tmp_path, override)
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    net = instantiate(cfg.model.net, **network_kwargs(datamodule.deployment_spec))
    assert isinstance(instantiate(cfg.model, net=net), OCRVNModule)
    callbacks = [instantiate(c) for c in cfg.callbacks.values()]
    logger = instantiate(cfg.logger)
    assert isinstance(instantiate(cfg.trainer, callbacks=callbacks, logger=logger), L.Trainer)


def test_smoke_training_writes_the_best_checkpoint(compose_config, pair_grids: Path, tmp_path: Path) -> None:
    metrics, objects = train(smoke_train(compose_config, pair_grids, tmp_path, "validate_untrained=true"))
    assert set(metrics) >= {"loss", "value_mae", "grad_mae", "unsafe_predicted_safe", "safe_predicted_unsafe"}
    assert all(np.isfinite(v) for v in metrics.values())
    assert set(objects["untrained"]) == set(metrics)
    best = tmp_path / "model" / "best.ckpt"
    assert objects["best_checkpoint"] == best and best.is_file()
    checkpoint = torch.load(best, weights_only=True)
    assert checkpoint["net_config"]["width"] == 32
    net = OCRValueNetwork(**checkpoint["net_config"])
    net.load_state_dict({k.removeprefix("net."): v for k, v in checkpoint["state_dict"].items()})


def test_fast_dev_run(compose_config, pair_grids: Path, tmp_path: Path) -> None:
    metrics, objects = train(smoke_train(compose_config, pair_grids, tmp_path, "+trainer.fast_dev_run=true"))
    assert objects["trainer"].global_step == 1


def test_resume_continues_the_step_count(compose_config, pair_grids: Path, tmp_path: Path) -> None:
    _, first = train(smoke_train(compose_config, pair_grids, tmp_path))
    assert first["trainer"].global_step == 2
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    resumed_cfg = smoke_train(
        compose_config, pair_grids, tmp_path / "again", f"ckpt_path={last}", "trainer.max_epochs=2"
    )
    _, resumed = train(resumed_cfg)
    assert resumed["trainer"].global_step == 4 and resumed["trainer"].current_epoch == 2
    checkpoint = torch.load(last, weights_only=True)
    assert checkpoint["hyper_parameters"]["precision"] in ("32", "bf16")  # what ran, not "auto"
    # a checkpoint from before deficit_horizon existed ran with its default, 0 s, and resumes
    del checkpoint["net_config"]["deficit_horizon"]
    torch.save(checkpoint, tmp_path / "older.ckpt")
    older = smoke_train(
        compose_config,
        pair_grids,
        tmp_path / "older",
        f"ckpt_path={tmp_path / 'older.ckpt'}",
        "trainer.max_epochs=2",
    )
    assert train(older)[1]["trainer"].global_step == 4
    scaled = smoke_train(
        compose_config, pair_grids, tmp_path / "scaled", f"ckpt_path={last}", "model.net.deficit_horizon=2.0"
    )
    with pytest.raises(ValueError, match="deficit_horizon: checkpoint 0.0, this model 2.0"):
        train(scaled)
    other = smoke_train(
        compose_config, pair_grids, tmp_path / "other", f"ckpt_path={last}", "model.net.width=16"
    )
    with pytest.raises(ValueError, match="width: checkpoint 32, this model 16"):
        train(other)
    moved = smoke_train(
        compose_config,
        pair_grids,
        tmp_path / "moved",
        f"ckpt_path={last}",
        "data.lidar.mounting_offset=[0.1,0]",
    )
    # the network's own config already names a changed sensor; the contract check backs it up
    with pytest.raises(
        ValueError, match=r"mounting_offset: checkpoint \[0.0, 0.0\], this model \[0.1, 0.0\]"
    ):
        train(moved)


def test_the_model_overfits_one_batch(pair_grids: Path) -> None:
    torch.manual_seed(0)
    batch = real_batch(pair_grids)
    net = OCRValueNetwork(width=64, depth=2, **network_kwargs(_deployment_spec(pair_grids)))
    module = OCRVNModule(net, optimizer=lambda params: torch.optim.Adam(params, lr=1e-3))
    optimizer = module.configure_optimizers()
    losses = []
    for _ in range(300):
        optimizer.zero_grad()
        value, grad = module.value_and_grad(batch)
        loss = (value - batch["value"]).pow(2).mean() + (grad - batch["grad"]).pow(2).sum(-1).mean()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 10


@pytest.mark.parametrize("method", ["explicit", "autograd"])
def test_validation_supervises_the_gradient(pair_grids: Path, method: str) -> None:
    torch.manual_seed(0)
    batch = real_batch(pair_grids)
    net = OCRValueNetwork(width=32, depth=2, **network_kwargs(_deployment_spec(pair_grids)))
    module = OCRVNModule(net, optimizer=lambda params: torch.optim.Adam(params), grad_method=method)
    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, inference_mode=False
    )
    metrics = trainer.validate(module, DataLoader([batch], batch_size=None), verbose=False)[0]
    _, expected_grad = net.value_and_grad_autograd(batch["state"], batch["disturbance_bound"], batch["lidar"])
    expected = (expected_grad - batch["grad"]).pow(2).sum(-1).mean().item()
    assert metrics["val/grad_mse"] > 0
    assert metrics["val/grad_mse"] == pytest.approx(expected, rel=1e-5)
    if method == "autograd":  # inference mode would silently cut the graph: refused up front
        strict = L.Trainer(
            logger=False, enable_checkpointing=False, enable_progress_bar=False, inference_mode=True
        )
        with pytest.raises(ValueError, match="inference_mode=false"):
            strict.validate(module, DataLoader([batch], batch_size=None), verbose=False)


def test_non_finite_loss_names_the_batch(pair_grids: Path) -> None:
    batch = real_batch(pair_grids)
    batch["value"][3] = float("nan")
    net = OCRValueNetwork(width=16, depth=1, **network_kwargs(_deployment_spec(pair_grids)))
    module = OCRVNModule(net, optimizer=lambda params: torch.optim.Adam(params))
    with pytest.raises(FloatingPointError, match=r"batch 7 .*'value': False"):
        module.training_step(batch, 7)


def test_bad_module_settings(pair_grids: Path) -> None:
    net = OCRValueNetwork(width=16, depth=1)
    with pytest.raises(ValueError, match="grad_method must be one of"):
        OCRVNModule(net, optimizer=torch.optim.Adam, grad_method="finite_differences")
    with pytest.raises(ValueError, match=r"precision must be one of .*'fp16'"):
        OCRVNModule(net, optimizer=torch.optim.Adam, precision="fp16")
    with pytest.raises(ValueError, match="compile=true needs model.grad_method=explicit"):
        OCRVNModule(net, optimizer=torch.optim.Adam, grad_method="autograd", compile=True)


@pytest.mark.skipif(not Path("/proc/cpuinfo").is_file(), reason="reads the CPU's flags from Linux")
def test_auto_precision_takes_bf16_only_where_the_cpu_has_bf16_units() -> None:
    """On an AVX2 CPU autocast emulates bf16 at a small fraction of float32's speed: auto picks "32"."""
    lines = [line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags")]
    if not lines:
        pytest.skip("/proc/cpuinfo has no x86 flags line")
    flags = set(lines[0].split(":", 1)[1].split())
    expected = bool(flags & {"amx_bf16", "avx512_bf16"})
    assert native_bf16(torch.device("cpu")) is expected
    module = OCRVNModule(OCRValueNetwork(width=8, depth=1), optimizer=torch.optim.Adam, precision="auto")
    module.on_fit_start()
    assert module.precision == ("bf16" if expected else "32")


def test_bf16_compiled_training_steps_follow_float32_eager_ones(pair_grids: Path) -> None:
    """The fast step (bf16 hidden layers, compiled) computes the float32 step's loss to bf16's
    accuracy, trains the same network as well, and validation scores the float32 network."""
    batch = real_batch(pair_grids, states=100)
    kwargs = network_kwargs(_deployment_spec(pair_grids))

    def losses(precision: str, compiled: bool) -> tuple[list[float], OCRVNModule]:
        torch.manual_seed(0)
        net = OCRValueNetwork(width=64, depth=3, **kwargs)
        module = OCRVNModule(
            net,
            optimizer=lambda params: torch.optim.Adam(params, lr=1e-3),
            precision=precision,
            compile=compiled,
        )
        optimizer, history = module.configure_optimizers(), []
        for _ in range(60):
            optimizer.zero_grad()
            value, grad = module.value_and_grad(batch)
            assert value.dtype == grad.dtype == torch.float32
            loss = (value - batch["value"]).pow(2).mean() + (grad - batch["grad"]).pow(2).sum(-1).mean()
            loss.backward()
            optimizer.step()
            history.append(loss.item())
        return history, module

    reference, _ = losses("32", False)
    fast, module = losses("bf16", True)
    assert fast[0] == pytest.approx(reference[0], rel=2e-2)
    assert fast[0] != reference[0]  # the hidden layers really ran in bf16
    late, late_reference = np.mean(fast[-10:]), np.mean(reference[-10:])
    assert late < fast[0] / 2 and late < 1.3 * late_reference
    module.eval()  # validation: the float32 network, as deployed
    value, grad = module.value_and_grad(batch)
    expected_value, expected_grad = module.net.value_and_grad(
        batch["state"], batch["disturbance_bound"], batch["lidar"]
    )
    torch.testing.assert_close(value, expected_value, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(grad, expected_grad, rtol=1e-5, atol=1e-5)


def _deployment_spec(grids: Path):
    from data.datamodule import GridPairDataModule

    datamodule = GridPairDataModule(grids, environments_per_batch=2)
    datamodule.setup("fit")
    return datamodule.deployment_spec


def _run(command: list[str], cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    result = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    return result


@pytest.mark.slow
def test_ddp_with_two_cpu_processes(pair_grids: Path, tmp_path: Path) -> None:
    _run(
        [
            sys.executable, str(REPO / "train.py"), "experiment=smoke", "trainer=ddp",
            "trainer.accelerator=cpu", "logger=csv", f"paths.grids={pair_grids}",
            f"paths.model={tmp_path}/model", f"hydra.run.dir={tmp_path}/run",
        ],
        cwd=tmp_path,
    )  # fmt: skip
    assert (tmp_path / "model" / "best.ckpt").is_file()
    metrics = (tmp_path / "run" / "csv" / "version_0" / "metrics.csv").read_text()
    assert "val/loss" in metrics


@pytest.mark.slow
def test_a_training_sweep_keeps_each_jobs_model_calibration_and_export(
    pair_grids: Path, tmp_path: Path
) -> None:
    _run(
        [
            sys.executable, str(REPO / "train.py"), "-m", "experiment=smoke", "seed=0,1", "logger=csv",
            f"paths.artifacts={tmp_path}", f"paths.grids={pair_grids}", f"hydra.sweep.dir={tmp_path}/sweep",
        ],
        cwd=tmp_path,
    )  # fmt: skip
    runs = tmp_path / "runs"
    assert sorted(p.name for p in runs.iterdir()) == ["experiment-smoke+seed-0", "experiment-smoke+seed-1"]
    models = set()
    for job, folder in enumerate(sorted(runs.iterdir())):
        models.add((folder / "model" / "best.ckpt").read_bytes())
        summary = json.loads((folder / "run.json").read_text())
        calibration = json.loads((folder / "calibration" / "calibration.json").read_text())
        assert summary["job"] == job and summary["overrides"] == ["experiment=smoke", f"seed={job}"]
        assert summary["delta"] == calibration["deployed"]["delta"]
        assert ValueFunction.load(folder / "export" / "ocr_vn.onnx").delta == pytest.approx(summary["delta"])
        assert (tmp_path / "sweep" / str(job) / "run.json").read_text() == (folder / "run.json").read_text()
    assert len(models) == 2  # two seeds, two models, neither overwritten
    assert not (tmp_path / "model").exists()
    table = (tmp_path / "sweep" / "sweep.md").read_text()
    assert "experiment=smoke seed=1" in table and str(runs / "experiment-smoke+seed-1") in table


def test_boundary_weighted_cosine_training_with_the_clearance_prior(
    compose_config, pair_grids: Path, tmp_path: Path
) -> None:
    overrides = (
        "model.net.clearance_prior=true", "model.boundary_weight=4", "model.scheduler=cosine",
        "model.warmup_steps=2", "data.near_fraction=0.5", "trainer.max_epochs=2",
    )  # fmt: skip
    metrics, objects = train(smoke_train(compose_config, pair_grids, tmp_path, *overrides))
    assert all(np.isfinite(v) for v in metrics.values())
    trainer = objects["trainer"]
    # 4 steps: warm-up to the peak over 2, then the cosine decays it to zero at the end
    schedule = trainer.lr_scheduler_configs[0].scheduler
    assert schedule.base_lrs[0] == pytest.approx(2e-4) and trainer.global_step == 4
    assert [schedule.lr_lambdas[0](step) for step in range(5)] == pytest.approx([0.5, 1.0, 1.0, 0.5, 0.0])
    net = load_network(objects["best_checkpoint"]).net
    assert net.config["clearance_prior"] and net.config["robot_radius"] == 0.3


def test_the_boundary_weight_counts_errors_near_the_boundary_more() -> None:
    torch.manual_seed(0)
    module = OCRVNModule(OCRValueNetwork(width=8, depth=1), torch.optim.Adam, boundary_weight=9.0)
    module.log = module.log_dict = lambda *args, **kwargs: None
    state, lidar = torch.zeros(2, 3), torch.full((2, 100), 5.0)
    batch = {
        "state": state,
        "disturbance_bound": torch.zeros(2, 2),
        "lidar": lidar,
        "grad": torch.zeros(2, 3),
    }
    batch["value"] = torch.tensor([0.0, 3.0])  # one pair on the boundary, one 3 m away
    with torch.no_grad():
        value, grad = module.value_and_grad(batch)
        loss = module._shared_step(batch, "train")
    weight = torch.tensor([10.0, 1.0 + 9.0 * math.exp(-100.0)])  # 1 + 9 exp(-(V / 0.3)^2)
    per_pair = (value - batch["value"]) ** 2 + grad.pow(2).sum(-1)
    assert loss.item() == pytest.approx(float((weight * per_pair).sum() / weight.sum()), rel=1e-5)


def test_the_overestimate_weight_counts_only_errors_that_rate_a_state_too_high() -> None:
    torch.manual_seed(0)
    module = OCRVNModule(OCRValueNetwork(width=8, depth=1), torch.optim.Adam, overestimate_weight=3.0)
    module.log = module.log_dict = lambda *args, **kwargs: None
    batch = {
        "state": torch.zeros(2, 3),
        "disturbance_bound": torch.zeros(2, 2),
        "lidar": torch.full((2, 100), 5.0),
        "grad": torch.zeros(2, 3),
    }
    with torch.no_grad():
        value, grad = module.value_and_grad(batch)
        batch["value"] = value + torch.tensor([-0.5, 0.5])  # rated 0.5 m too high, then 0.5 m too low
        loss = module._shared_step(batch, "train")
    value_term = torch.tensor([4.0 * 0.25, 0.25])  # (1 + 3) for the over-estimate only
    assert loss.item() == pytest.approx(float((value_term + grad.pow(2).sum(-1)).mean()), rel=1e-5)
    with pytest.raises(ValueError, match="overestimate_weight must be >= 0, got -1"):
        OCRVNModule(OCRValueNetwork(width=8, depth=1), torch.optim.Adam, overestimate_weight=-1.0)


def test_quiet_dependencies_hides_only_the_messages_it_names() -> None:
    shown = [
        ("Your `IterableDataset` has `__len__` defined.", UserWarning, "ocr_vn.module"),  # not Lightning's
        ("The number of training batches (2) is smaller", UserWarning, "lightning.pytorch.utilities.data"),
    ]
    pytree = "lightning.pytorch.utilities._pytree"
    hidden = [
        ("Your `IterableDataset` has `__len__` defined.", UserWarning, "lightning.pytorch.utilities.data"),
        ("`isinstance(treespec, LeafSpec)` is deprecated", FutureWarning, pytree),
    ]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        quiet_dependencies()
        for message, category, module in shown + hidden:
            warnings.warn_explicit(message, category, f"{module}.py", 1, module=module)
    assert [(str(w.message), w.category) for w in caught] == [(m, c) for m, c, _ in shown]
    assert logging.getLogger("gcsfs").getEffectiveLevel() == logging.WARNING

    def record(message: str) -> logging.LogRecord:
        return logging.LogRecord("lightning.pytorch", logging.INFO, "", 0, message, None, None)

    assert not _LITLOGGER_TIP.filter(record("💡 Tip: x")) and _LITLOGGER_TIP.filter(record("GPU available"))


def test_the_wandb_logger_does_not_pass_the_anonymous_setting(tmp_path: Path) -> None:
    from lightning.pytorch.loggers import WandbLogger

    logger = _without_anonymous(WandbLogger(save_dir=str(tmp_path), offline=True))
    assert "anonymous" not in logger._wandb_init
    asked = _without_anonymous(WandbLogger(save_dir=str(tmp_path), offline=True, anonymous=True))
    assert asked._wandb_init["anonymous"] == "allow"  # what a user asks for still reaches wandb
