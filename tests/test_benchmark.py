"""The MuJoCo benchmark: pairing, aggregation, resumption, and the smoke run end to end."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sim.benchmark.runner
import sim.filters.grids
from ocr_vn.runtime import SpeedLimit
from ocr_vn.utils import wilson_interval
from sim.benchmark.conditions import trial_condition
from sim.benchmark.replay import SEVERITY, replay
from sim.benchmark.report import plot_rates
from sim.benchmark.results import read_trajectories
from sim.benchmark.runner import aggregate, benchmark, check_settings
from sim.benchmark.spec import BenchmarkSpec
from sim.filter_settings import FilterSettings

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def episode_counter(monkeypatch) -> list:
    """The specs of the episodes the benchmark runs, by either engine (in this process: the smoke
    run has one worker)."""
    specs = []
    serial, lockstep = sim.benchmark.runner.run_episode, sim.benchmark.runner.lockstep_results

    def counting(spec, *args, **kwargs):
        specs.append(spec)
        return serial(spec, *args, **kwargs)

    def counting_batch(batch, *args, **kwargs):
        specs.extend(batch)
        return lockstep(batch, *args, **kwargs)

    monkeypatch.setattr(sim.benchmark.runner, "run_episode", counting)
    monkeypatch.setattr(sim.benchmark.runner, "lockstep_results", counting_batch)
    return specs


def smoke_benchmark(compose_config, artifacts: Path, out: Path, *overrides: str):
    return compose_config(
        "sim", ["experiment=smoke", f"paths.artifacts={artifacts}", f"benchmark.output_dir={out}", *overrides]
    )


def read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_smoke_benchmark_writes_every_output_and_pairs_trials(
    compose_config, exported_smoke: Path, tmp_path: Path
) -> None:
    summary = benchmark(smoke_benchmark(compose_config, exported_smoke, tmp_path))
    for name in (
        "trials.csv",
        "summary.csv",
        "report.md",
        "rates.png",
        "safety_grid.png",
        "trajectories.png",
        "calibration_levels.json",
        "trajectories/hard_0000.npz",
    ):
        assert (tmp_path / name).stat().st_size > 0
    assert not (tmp_path / "trajectories" / "hard_0001.npz").exists()  # saved_scenes = 1
    saved = read_trajectories(tmp_path / "trajectories" / "hard_0000.npz")
    assert [e.filter for e in saved.episodes] == ["none", "ocr", "cbf"]
    rows = read(tmp_path / "trials.csv")
    trial_zero = {r["filter"]: r for r in rows if r["trial"] == "0"}
    for episode in saved.episodes:  # the figure's trajectories are the table's episodes
        assert episode.outcome == trial_zero[episode.filter]["outcome"]
        assert len(episode.poses) * 0.02 == pytest.approx(float(trial_zero[episode.filter]["duration"]))
    assert len(rows) == 2 * 3  # scenes x filters
    assert {r["filter"] for r in rows} == {"none", "ocr", "cbf"}
    for trial in ("0", "1"):
        conditions = {(r["payload"], r["friction"]) for r in rows if r["trial"] == trial}
        assert len(conditions) == 1  # every filter saw the same scene
    assert {(s["filter"], s["trials"]) for s in summary} == {("none", 2), ("ocr", 2), ("cbf", 2)}
    assert "| NVE/agile | ocr |" in (tmp_path / "report.md").read_text()
    # the worst trial of a cell, replayed exactly, as a video and a log
    chosen = ["replay.filter=ocr", "replay.worst=1", "replay.log=true", "replay.camera=arena"]
    common = ["experiment=smoke", f"paths.artifacts={exported_smoke}", f"benchmark.output_dir={tmp_path}"]
    replay_cfg = compose_config("replay", [*common, *chosen])
    video, recording = replay(replay_cfg)
    worst = min(
        (r for r in rows if r["filter"] == "ocr"),
        key=lambda r: (SEVERITY[r["outcome"]], float(r["q_bar"] or 0)),
    )
    assert video.name == f"NVE_agile_ocr_hard_{int(worst['trial']):04d}.mp4" and video.stat().st_size > 0
    assert recording.suffix == ".mcap" and recording.stat().st_size > 0


@pytest.mark.parametrize("engine", ["lockstep", "serial"])
def test_a_resumed_run_adds_nothing_and_recomputes_only_what_is_missing(
    compose_config, exported_smoke: Path, tmp_path: Path, episode_counter: list, engine: str
) -> None:
    cfg = smoke_benchmark(compose_config, exported_smoke, tmp_path, f"benchmark.engine={engine}")
    benchmark(cfg)
    assert len(episode_counter) == 2 * 3  # scenes x filters
    before = (tmp_path / "trials.csv").read_text()
    benchmark(cfg)
    assert len(episode_counter) == 6  # every scene on disk: no episode runs
    assert (tmp_path / "trials.csv").read_text() == before
    (tmp_path / "trials" / "hard_0001.csv").unlink()
    benchmark(cfg)
    assert len(episode_counter) == 9 and {s.seed for s in episode_counter[6:]} == {1}  # scene 1 only
    assert (tmp_path / "trials.csv").read_text() == before  # episodes are deterministic
    for changed in ("benchmark.timeout=5.0", "filter.speed_limit.enabled=true"):
        with pytest.raises(ValueError, match="other settings"):
            benchmark(smoke_benchmark(compose_config, exported_smoke, tmp_path, changed))


def test_the_lockstep_engine_writes_the_serial_engines_files(
    compose_config, exported_smoke: Path, tmp_path: Path
) -> None:
    """Both engines leave the same trials, summary and saved trajectories (so report, resume and
    replay read them alike); lockstep batches of two scenes cut the smoke run's three scenes 2 + 1."""
    trials = ["benchmark.trials=3", "benchmark.lockstep_scenes=2"]
    for engine in ("serial", "lockstep"):
        benchmark(
            smoke_benchmark(
                compose_config, exported_smoke, tmp_path / engine, f"benchmark.engine={engine}", *trials
            )
        )
    for name in ("trials.csv", "summary.csv", "settings.json"):
        assert (tmp_path / "lockstep" / name).read_text() == (tmp_path / "serial" / name).read_text(), name
    saved = [
        read_trajectories(tmp_path / engine / "trajectories" / "hard_0000.npz")
        for engine in ("serial", "lockstep")
    ]
    for a, b in zip(saved[0].episodes, saved[1].episodes, strict=True):
        assert (a.filter, a.outcome) == (b.filter, b.outcome)
        np.testing.assert_array_equal(a.poses, b.poses)


def test_a_killed_lockstep_batch_keeps_the_scenes_it_finished(
    compose_config, exported_smoke: Path, tmp_path: Path, episode_counter: list, monkeypatch
) -> None:
    """Each scene's file is written when its last episode ends, so a batch killed midway leaves the
    finished scenes on disk and the rerun runs only the others."""
    cfg = smoke_benchmark(compose_config, exported_smoke, tmp_path, "benchmark.lockstep_scenes=2")
    real = sim.benchmark.runner.write_scene

    def killed_after_one(settings, difficulty, trial, *args):
        if list((tmp_path / "trials").glob("*.csv")):
            raise KeyboardInterrupt
        return real(settings, difficulty, trial, *args)

    monkeypatch.setattr(sim.benchmark.runner, "write_scene", killed_after_one)
    with pytest.raises(KeyboardInterrupt):
        benchmark(cfg)
    (finished,) = [p.name for p in (tmp_path / "trials").glob("*.csv")]
    monkeypatch.setattr(sim.benchmark.runner, "write_scene", real)
    benchmark(cfg)
    assert len(episode_counter) == 2 * 3 + 3  # the rerun ran the unfinished scene alone
    assert {s.seed for s in episode_counter[6:]} == {1 - int(finished[-5])}


def test_benchmark_folders_share_the_oracles_grids(
    compose_config, exported_smoke: Path, tmp_path: Path, monkeypatch
) -> None:
    """The grids do not depend on the model or the folder: a second benchmark, into another
    folder, reads every grid the first solved and solves none."""
    shared, first, second = tmp_path / "oracle", tmp_path / "first", tmp_path / "second"
    overrides = ["benchmark.filters=[oracle_fixed]", f"benchmark.oracle_dir={shared}"]
    benchmark(smoke_benchmark(compose_config, exported_smoke, first, *overrides))
    solved = sorted(p.name for p in shared.glob("*.npz"))
    assert len(solved) == 2  # one scene each, at the fixed bound

    def no_solve(*args, **kwargs):
        raise AssertionError("a grid on disk was solved again")

    monkeypatch.setattr(sim.filters.grids, "_solver", no_solve)
    benchmark(smoke_benchmark(compose_config, exported_smoke, second, *overrides))
    assert sorted(p.name for p in shared.glob("*.npz")) == solved
    assert not (first / "oracle").exists() and not (second / "oracle").exists()
    assert (second / "trials.csv").read_text() == (first / "trials.csv").read_text()
    default = BenchmarkSpec.from_config(smoke_benchmark(compose_config, exported_smoke, second))
    assert default.oracle_folder == exported_smoke / "oracle"


def test_scenes_are_a_pure_function_of_seed_difficulty_and_index() -> None:
    a, b = trial_condition(0, "hard", 3), trial_condition(0, "hard", 3)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    assert (a.payload, a.friction) == (b.payload, b.friction)
    assert 0.5 <= abs(a.payload) <= 1.0 and (0.5 <= a.friction <= 0.75 or 1.25 <= a.friction <= 1.5)
    easy = trial_condition(0, "easy", 3)
    assert (easy.payload, easy.friction) == (0.0, 1.0)
    assert not np.array_equal(trial_condition(0, "hard", 4).obstacles, a.obstacles)
    with pytest.raises(ValueError, match="difficulty 'extreme' not found"):
        trial_condition(0, "extreme", 0)


def test_aggregation_on_hand_made_rows() -> None:
    def row(outcome: str, v: float, filter_name: str = "ocr") -> dict:
        cell = {"difficulty": "hard", "planner": "PS", "policy": "agile", "filter": filter_name, "delta": 1.0}
        return {**cell, "outcome": outcome, "v_bar": v, "r_bar": 0.1, "q_bar": v / 10, "stall": v / 100}

    rows = [
        row("success", 1.0),
        row("success", 2.0),
        row("success", 3.0),
        row("collision", 9.0),
        row("timeout", 0.0, "none"),
    ]
    summary = {s["filter"]: s for s in aggregate(rows)}
    ocr = summary["ocr"]
    assert (
        ocr["trials"] == 4 and ocr["success"] == 0.75 and ocr["collision"] == 0.25 and ocr["timeout"] == 0.0
    )
    assert ocr["v_bar"] == pytest.approx(2.0)  # over the successful trials only
    assert ocr["q_bar"] == pytest.approx(0.2)  # the mean of the successful trials' minimum clearances
    assert ocr["stall"] == pytest.approx((1 + 2 + 3 + 9) / 400)  # over every trial
    assert np.isnan(ocr["first_intervention"])  # no trial defines it
    # the Wilson interval of 3 of 4, by its formula
    assert (ocr["success_lo"], ocr["success_hi"]) == pytest.approx((0.30064, 0.95441), abs=1e-4)
    assert np.isnan(summary["none"]["v_bar"]) and summary["none"]["timeout"] == 1.0
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_the_rates_figure_orders_difficulties_and_draws_each_cells_interval(tmp_path: Path) -> None:
    outcomes = {"easy": ["success"] * 4, "medium": ["success", "success", "collision", "timeout"]}
    outcomes["hard"] = ["success", "collision", "collision", "collision"]
    rows = [
        {"difficulty": d, "planner": "NVE", "policy": "agile", "filter": f, "delta": None, "outcome": o,
         "v_bar": 1.0, "r_bar": 0.1, "q_bar": 0.1, "stall": 0.0}
        for d, cell in outcomes.items() for f in ("none", "ocr") for o in cell
    ]  # fmt: skip
    summary = sorted(aggregate(rows), key=lambda e: (e["difficulty"], e["filter"]))  # easy, hard, medium
    fig = plot_rates(summary, tmp_path / "rates.png")
    assert (tmp_path / "rates.png").is_file()
    axes = [ax for ax in fig.axes if ax.get_title()]
    order = ("easy", "medium", "hard")
    assert [ax.get_title() for ax in axes] == [f"{d} (n = 4 trials per cell)" for d in order]
    for ax, difficulty in zip(axes, order, strict=True):
        # one whisker per outcome and filter: success at [lo, hi], collision at [-hi, -lo]
        drawn = sorted(
            tuple(np.round(np.sort(segment[:, 1]), 6))
            for container in ax.containers
            if type(container).__name__ == "ErrorbarContainer"
            for segment in container.lines[2][0].get_segments()
        )
        cells = [e for e in summary if e["difficulty"] == difficulty]
        expected = sorted(
            tuple(np.round(bounds, 6))
            for e in cells
            for bounds in ((e["success_lo"], e["success_hi"]), (-e["collision_hi"], -e["collision_lo"]))
        )
        assert drawn == expected
    assert fig.legends and not axes[0].get_legend()  # the legend lies outside the panels


def test_multirun_jobs_report_one_table(compose_config, exported_smoke: Path, tmp_path: Path) -> None:
    # two jobs of a sweep over difficulties, sharing the output folder
    benchmark(smoke_benchmark(compose_config, exported_smoke, tmp_path, "benchmark.difficulties=[easy]"))
    summary = benchmark(
        smoke_benchmark(compose_config, exported_smoke, tmp_path, "benchmark.difficulties=[hard]")
    )
    assert {s["difficulty"] for s in summary} == {"easy", "hard"}
    report = (tmp_path / "report.md").read_text()
    assert "### easy" in report and "### hard" in report


def test_shards_of_a_joblib_multirun_merge_into_the_tables_of_one_run(compose_config, tmp_path: Path) -> None:
    """Two shards through Hydra's joblib launcher, merged by the multirun's callback, write the
    files of one run over the same scenes (the scenes are split 2 / 1, so each shard has work)."""
    overrides = ("experiment=smoke", "benchmark.filters=[none,cbf]", "benchmark.trials=3",
                 "benchmark.policies=[agile,smooth]", f"paths.artifacts={tmp_path}")  # fmt: skip
    done = run_entry_point(
        "sim.benchmark", "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", *overrides,
        "benchmark.shards=2", "benchmark.shard=0,1", f"benchmark.output_dir={tmp_path / 'sharded'}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    printed = done.stdout + done.stderr
    assert "shard 1 of 2 done" in printed and "2 scenes (shard 0 of 2)" in printed
    benchmark(compose_config("sim", [*overrides, f"benchmark.output_dir={tmp_path / 'whole'}"]))
    for name in ("trials.csv", "summary.csv", "report.md"):
        whole, sharded = (tmp_path / "whole" / name).read_text(), (tmp_path / "sharded" / name).read_text()
        assert sharded == whole.replace(str(tmp_path / "whole"), str(tmp_path / "sharded")), name
    assert len(read(tmp_path / "sharded" / "trials.csv")) == 3 * 2 * 2


def test_a_held_out_run_from_first_trial_repeats_those_scenes_of_a_longer_run(
    compose_config, tmp_path: Path
) -> None:
    """Scenes first_trial, ... of a held-out run are the same episodes as in a run from scene 0, and
    a folder holding both ranges reports them together."""
    overrides = ("benchmark.filters=[none,cbf]", "benchmark.difficulties=[hard]", "benchmark.planners=[PS]")
    benchmark(smoke_benchmark(compose_config, tmp_path, tmp_path / "whole", *overrides, "benchmark.trials=3"))
    held_out = smoke_benchmark(
        compose_config, tmp_path, tmp_path / "held_out", *overrides, "benchmark.trials=1",
        "benchmark.first_trial=2",
    )  # fmt: skip
    assert BenchmarkSpec.from_config(held_out).scenes() == [("hard", 2)]
    benchmark(held_out)
    (scene,) = (tmp_path / "held_out" / "trials").glob("*.csv")
    assert scene.name == "hard_0002.csv"
    assert scene.read_text() == (tmp_path / "whole" / "trials" / scene.name).read_text()
    summary = benchmark(
        smoke_benchmark(compose_config, tmp_path, tmp_path / "held_out", *overrides, "benchmark.trials=2")
    )
    assert {s["trials"] for s in summary} == {3}  # scenes 0, 1 added beside 2
    with pytest.raises(ValueError, match=r"benchmark.first_trial must be an integer >= 0, got -1"):
        BenchmarkSpec.from_config(
            smoke_benchmark(compose_config, tmp_path, tmp_path, "benchmark.first_trial=-1")
        )


def test_a_shard_outside_the_shards_is_refused(compose_config, tmp_path: Path) -> None:
    cfg = smoke_benchmark(compose_config, tmp_path, tmp_path, "benchmark.shards=2", "benchmark.shard=2")
    with pytest.raises(ValueError, match=r"benchmark.shard must be in \[0, 1\] \(shards 2\), got 2"):
        BenchmarkSpec.from_config(cfg)


def test_a_delta_sweep_runs_one_model_at_each_level(
    compose_config, exported_smoke: Path, tmp_path: Path, episode_counter: list
) -> None:
    cfg = smoke_benchmark(
        compose_config, exported_smoke, tmp_path, "benchmark.deltas=[0.25,1.5]",
        "benchmark.filters=[none,ocr,ocr_no_cal]", "benchmark.trials=1",
    )  # fmt: skip
    summary = benchmark(cfg)
    # none and ocr_no_cal once (a sweep does not change them), ocr once per level
    assert [(s.filter, s.delta) for s in episode_counter] == [
        ("none", None), ("ocr", 0.25), ("ocr", 1.5), ("ocr_no_cal", None)
    ]  # fmt: skip
    rows = read(tmp_path / "trials.csv")
    assert [(r["filter"], r["delta"]) for r in rows] == [
        ("none", ""),
        ("ocr", "0.25"),
        ("ocr", "1.5"),
        ("ocr_no_cal", "0.0"),
    ]
    assert {(s["filter"], s["delta"]) for s in summary} == {
        ("none", None),
        ("ocr", 0.25),
        ("ocr", 1.5),
        ("ocr_no_cal", 0.0),
    }
    assert (tmp_path / "delta_sweep.png").stat().st_size > 0
    levels = json.loads((tmp_path / "calibration_levels.json").read_text())
    assert levels["statistics"]["paper"][0]["eps"] == 0.1  # what the figure marks
    assert "| NVE/agile | ocr | 1.50 |" in (tmp_path / "report.md").read_text()


def test_hmn_is_reported_by_collisions_and_interventions(
    compose_config, exported_smoke: Path, tmp_path: Path
) -> None:
    overrides = ("benchmark.planners=[HMN]", "benchmark.filters=[none,cbf]", "benchmark.trials=1")
    benchmark(smoke_benchmark(compose_config, exported_smoke, tmp_path, *overrides))
    report = (tmp_path / "report.md").read_text()
    assert "| operator | filter | delta (m) | collision | first intervention (s) |" in report
    assert "| HMN/agile | cbf |" in report and "| success |" not in report


def test_the_benchmark_settings_are_checked_with_their_names(compose_config, tmp_path: Path) -> None:
    cfg = smoke_benchmark(compose_config, tmp_path, tmp_path, "benchmark.filters=[none,mpc]")
    with pytest.raises(
        ValueError, match=r"benchmark.filters: \['mpc'\] not found; available: .*'oracle_fixed'"
    ):
        BenchmarkSpec.from_config(cfg)
    with pytest.raises(ValueError, match="benchmark.trials must be an integer >= 1, got 0"):
        BenchmarkSpec.from_config(smoke_benchmark(compose_config, tmp_path, tmp_path, "benchmark.trials=0"))
    with pytest.raises(
        ValueError, match=r"benchmark.engine 'gpu' not found; available: \('lockstep', 'serial'\)"
    ):
        BenchmarkSpec.from_config(smoke_benchmark(compose_config, tmp_path, tmp_path, "benchmark.engine=gpu"))
    with pytest.raises(ValueError, match="benchmark.lockstep_scenes must be an integer >= 1, got 0"):
        BenchmarkSpec.from_config(
            smoke_benchmark(compose_config, tmp_path, tmp_path, "benchmark.lockstep_scenes=0")
        )
    with pytest.raises(ValueError, match=r"filter.speed_limit: unknown keys \['ceiling'\]; expected enabled"):
        BenchmarkSpec.from_config(
            smoke_benchmark(compose_config, tmp_path, tmp_path, "+filter.speed_limit.ceiling=1.0")
        )
    with pytest.raises(ValueError, match="speed limit floor must be >= 0, got -0.1"):
        BenchmarkSpec.from_config(
            smoke_benchmark(
                compose_config,
                tmp_path,
                tmp_path,
                "filter.speed_limit.enabled=true",
                "filter.speed_limit.floor=-0.1",
            )
        )
    limited = ["filter.speed_limit.enabled=true", "filter.speed_limit.share=0.5"]
    spec = BenchmarkSpec.from_config(smoke_benchmark(compose_config, tmp_path, tmp_path, *limited))
    assert spec.speed_limit == SpeedLimit(share=0.5, floor=0.2)
    assert spec.stored()["speed_limit"] == {"share": 0.5, "floor": 0.2}
    assert next(spec.episodes(trial_condition(0, "easy", 0), 0)).speed_limit == spec.speed_limit
    paper = BenchmarkSpec.from_config(compose_config("sim", ["experiment=paper"]))
    assert paper.trials == 100 and "oracle_fixed" in paper.filters and paper.objective == "paper"
    assert paper.speed_limit is None and paper.stored()["speed_limit"] is None


def run_entry_point(module: str, *overrides: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", module, *overrides], cwd=ROOT, capture_output=True, text=True, timeout=600
    )


def test_the_episode_entry_point_runs_under_the_smoke_experiment(
    exported_smoke: Path, tmp_path: Path
) -> None:
    done = run_entry_point(
        "sim.apps.episode", "experiment=smoke", f"paths.artifacts={exported_smoke}", f"output_dir={tmp_path}",
        f"hydra.run.dir={tmp_path / 'run'}", "planner=NVE", "filter.name=ocr", "timeout=1.0",
        "video.enabled=true", "video.camera=arena", "log=true", "bag=true",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    for name in ("episode.png", "episode.mp4", "episode.mcap", "episode_bag/metadata.yaml"):
        assert (tmp_path / name).stat().st_size > 0


def test_the_benchmark_entry_point_runs_under_the_smoke_experiment(
    exported_smoke: Path, tmp_path: Path
) -> None:
    done = run_entry_point(
        "sim.benchmark", "experiment=smoke", f"paths.artifacts={exported_smoke}",
        f"benchmark.output_dir={tmp_path}", f"hydra.run.dir={tmp_path / 'run'}", "benchmark.trials=1",
        "benchmark.timeout=1.0",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "| NVE/agile | ocr |" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize("experiment", ["smoke", "paper"])
def test_the_sim_entry_points_compose_under_every_experiment(compose_config, experiment: str) -> None:
    from sim.apps.episode import episode_from_config

    spec = episode_from_config(compose_config("episode", [f"experiment={experiment}"]))
    assert spec.filter == "ocr" and spec.objective == "paper"
    assert isinstance(compose_config("episode", [f"experiment={experiment}"]).onnx, str)
    settings = BenchmarkSpec.from_config(compose_config("sim", [f"experiment={experiment}"]))
    assert settings.onnx.endswith("ocr_vn.onnx")


def test_the_benchmark_solves_grids_on_single_threaded_xla_unless_the_user_chose(monkeypatch) -> None:
    runner, single = sim.benchmark.runner, sim.benchmark.runner.SINGLE_THREADED_XLA
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    runner.single_threaded_xla()
    assert runner.os.environ["XLA_FLAGS"] == single
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")  # other flags are kept
    runner.single_threaded_xla()
    assert runner.os.environ["XLA_FLAGS"].split() == ["--xla_dump_to=/tmp/x", *single.split()]
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")  # the user's threading stays
    runner.single_threaded_xla()
    assert runner.os.environ["XLA_FLAGS"] == "--xla_cpu_multi_thread_eigen=true"


def test_a_folder_refuses_a_retrained_model_and_names_what_differs(
    exported_smoke: Path, tmp_path: Path
) -> None:
    """A model retrained into the same path must not be mixed with the old one's trials."""
    model = tmp_path / "ocr_vn.onnx"
    model.write_bytes((exported_smoke / "export" / "ocr_vn.onnx").read_bytes())
    out = tmp_path / "folder"
    out.mkdir()
    spec = BenchmarkSpec(onnx=str(model), output_dir=str(out), filters=("ocr",))
    check_settings(out, spec)  # the first run stores its settings
    check_settings(out, spec)  # the same model and settings resume
    before = json.loads((out / "settings.json").read_text())["model_sha256"]
    model.write_bytes(model.read_bytes() + b"\0")  # another file at the same path
    with pytest.raises(ValueError, match=rf"model_sha256: '{before}' there, '[0-9a-f]{{64}}' now"):
        check_settings(out, spec)
    with pytest.raises(ValueError, match=r"timeout: 60.0 there, 5.0 now"):
        check_settings(
            out, BenchmarkSpec(onnx=str(model), output_dir=str(out), filters=("ocr",), timeout=5.0)
        )


def test_a_folder_names_each_filter_setting_and_profile_that_differs_and_records_the_code(
    tmp_path: Path, caplog
) -> None:
    """A changed lead is refused by its own fields (the setting and each profile it changes); the
    code version is recorded and a resume under other code keeps its trials, with a warning."""
    out = tmp_path / "folder"
    out.mkdir()
    spec = BenchmarkSpec(
        onnx="none.onnx", output_dir=str(out), filters=("cbf",), policies=("agile", "smooth")
    )
    check_settings(out, spec)
    stored = json.loads((out / "settings.json").read_text())
    assert stored["row_format"] == 5 and stored["profiles"]["smooth"] == {"box": None, "lead": 0.2}
    assert stored["filter_settings"]["cbf_lead"] is True and set(stored["code"]) == {
        "version",
        "commit",
        "modified",
    }
    changed = BenchmarkSpec(
        onnx="none.onnx", output_dir=str(out), filters=("cbf",), policies=("agile", "smooth"),
        filter_settings=FilterSettings(lead=0.3),
    )  # fmt: skip
    with pytest.raises(ValueError) as refused:
        check_settings(out, changed)
    assert "filter_settings.lead: None there, 0.3 now" in str(refused.value)
    assert "profiles.agile.lead: 0.0 there, 0.3 now; profiles.smooth.lead: 0.2 there, 0.3 now" in str(
        refused.value
    )
    stored["code"] = {"version": "0.0.1", "commit": "0" * 40, "modified": False}
    (out / "settings.json").write_text(json.dumps(stored))
    with caplog.at_level("WARNING"):
        check_settings(out, spec)  # other code, the same settings: resumed
    assert "was started by code" in caplog.text and "no setting differs" in caplog.text
