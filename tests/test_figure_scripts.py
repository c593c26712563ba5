"""Every figure script in ``docs/scripts/`` runs at a smoke size on the smoke artifacts, so that a
renamed function or a changed file layout breaks CI rather than the next regeneration of a figure.

Each script's ``main(argv)`` is called in this process (the Go1's compiled kernels and the imports
are shared with the rest of the suite). A plotting script must write a PNG of a plausible size
with something drawn on it; a printing script must print the figures its docstring promises. The
values are not checked: the smoke model is trained for one epoch.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from matplotlib.image import imread

from data.store import GridStore

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "docs" / "scripts"
# the scripts that render the pages' result tables and the config reference draw no figure
NOT_FIGURES = {"results.py", "gen_config.py", "table_iii.py"}
TESTED = {
    "bag_example.py", "boundary_error.py", "delta_sweep.py", "go1_deadlock.py", "go1_state_estimate.py",
    "family_videos.py", "lead.py", "moving_videos.py", "speed_limit_wall.py", "thin_obstacles.py",
}  # fmt: skip
FLOAT = r"[-+]?\d+\.\d+"
HAS_GO1 = importlib.util.find_spec("mujoco_playground") is not None  # located, never imported here
needs_go1 = pytest.mark.skipif(
    not HAS_GO1, reason="the Go1 model needs `pip install --no-deps playground==0.2.0`"
)


def script(name: str) -> ModuleType:
    """``docs/scripts/<name>.py`` as a module (the folder is not a package)."""
    spec = importlib.util.spec_from_file_location(f"figure_script_{name}", SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def check_png(path: Path, least: tuple[int, int] = (300, 800)) -> np.ndarray:
    """The image at ``path``, checked: RGB(A), at least ``least`` (rows, columns) pixels, not blank."""
    assert path.is_file(), f"{path} was not written"
    image = imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4), image.shape
    assert image.shape[0] >= least[0] and image.shape[1] >= least[1], image.shape
    rgb = image[..., :3].reshape(-1, 3)
    assert rgb.std() > 0.05, "the figure is blank"
    assert len(np.unique(rgb, axis=0)) > 50, "the figure has almost nothing drawn on it"
    return image


def test_every_figure_script_has_a_smoke_run() -> None:
    present = {p.name for p in SCRIPTS.glob("*.py")} - NOT_FIGURES
    assert present == TESTED, "add the new script's smoke run (or name it in NOT_FIGURES)"


def test_boundary_error_prints_both_splits_and_both_breakdowns(smoke_artifacts: Path, capsys) -> None:
    script("boundary_error").main([str(smoke_artifacts), "200"])
    out = capsys.readouterr().out
    counts = re.search(r"^near-boundary points: train ([\d,]+), calib ([\d,]+)$", out, re.M)
    assert counts, out
    calib = int(counts.group(2).replace(",", ""))
    value = rf"({FLOAT}|-)"  # an empty bin prints "-"
    row = rf"(.+?)\s+{value}\s+{value}\s+{value}\s+{value}\s+([\d,]+)"
    assert re.search(rf"^near-boundary mean \|V_psi - V\|: train {value} m, calib {value} m$", out, re.M), out
    for title in ("dbar_xy (m/s)", "l - V (m)"):
        table = out.split(title, 1)[1].strip().split("\n\n")[0].splitlines()
        assert table[0].split() == ["train", "MAE", "bias", "calib", "MAE", "bias", "points"]
        rows = [re.fullmatch(row, line) for line in table[1:]]
        assert len(rows) == 4 and all(rows), table
        # each breakdown splits the calib split's near-boundary points into its bins
        assert sum(int(r.group(6).replace(",", "")) for r in rows) == calib, table
    assert re.search(
        rf"^calib deficit / \(dbar_xy T\), T = [\d.]+ s, [\d,]+ points with dbar_xy > 0.05 m/s: "
        rf"median {FLOAT}, 90th {FLOAT}, 99th {FLOAT}; above 1 on {FLOAT}%$",
        out,
        re.M,
    ), out


def test_thin_obstacles_prints_each_threshold_and_the_unsafe_points(smoke_artifacts: Path, capsys) -> None:
    script("thin_obstacles").main([str(smoke_artifacts), "--points", "20"])
    out = capsys.readouterr().out
    total = 20 * len(GridStore.open(smoke_artifacts, "calib").indices)
    for threshold in ("0.5", "1.0", "2.0"):
        line = re.search(
            rf"^V_psi - V > {threshold} m: (\d+) of (\d+) points in (\d+) environments; "
            rf"(\d+) of them have an obstacle between the rays",
            out,
            re.M,
        )
        assert line, out
        over, points, environments, found = map(int, line.groups())
        assert points == total and found <= over <= points and environments <= over, line.group(0)
    assert re.search(r"^unsafe points: \d+", out, re.M), out


@pytest.fixture(scope="module")
def delta_sweep_folder(compose_config, exported_smoke: Path, tmp_path_factory) -> Path:
    """A two-level sweep of the smoke model: one hard scene, NVE and HMN, 1 s episodes."""
    from sim.benchmark.runner import benchmark

    out = tmp_path_factory.mktemp("delta_sweep")
    overrides = [
        "experiment=smoke", f"paths.artifacts={exported_smoke}", f"benchmark.output_dir={out}",
        "benchmark.deltas=[0.25,1.5]", "benchmark.filters=[ocr]", "benchmark.planners=[NVE,HMN]",
        "benchmark.trials=1", "benchmark.timeout=1.0",
    ]  # fmt: skip
    benchmark(compose_config("sim", overrides))
    return out


def test_delta_sweep_draws_one_or_two_sweeps(delta_sweep_folder: Path, tmp_path: Path, capsys) -> None:
    module = script("delta_sweep")
    assert module.FIGURE == ROOT / "docs" / "figures" / "delta_sweep.png"  # the default output
    figure = tmp_path / "sweep.png"
    folder = str(delta_sweep_folder)
    module.main([folder, "smoke", folder, "again", "--output", str(figure)])
    assert f"wrote {figure}" in capsys.readouterr().out
    check_png(figure, least=(300, 1200))  # four panels side by side
    with pytest.raises(SystemExit):  # a folder without its label
        module.main([folder, "smoke", folder, "--output", str(figure)])


@needs_go1
def test_go1_state_estimate_draws_one_short_episode(smoke_model: Path, tmp_path: Path, capsys) -> None:
    module = script("go1_state_estimate")
    assert module.FIGURE == ROOT / "docs" / "figures" / "go1_state_estimate.png"
    figure = tmp_path / "state.png"
    module.main([str(figure), "--model", str(smoke_model), "--timeout", "0.6"])
    out = capsys.readouterr().out
    assert re.search(
        rf"^outcome \w+ at {FLOAT} s; RMS velocity error forward {FLOAT}, lateral {FLOAT} m/s; "
        rf"RMS tilt error {FLOAT} rad; max xy error {FLOAT} m",
        out,
        re.M,
    ), out
    assert "no model" not in out  # the OCR filter ran on the smoke model
    check_png(figure, least=(600, 900))


@needs_go1
def test_go1_deadlock_draws_both_yaw_rate_limits(tmp_path: Path, capsys) -> None:
    module = script("go1_deadlock")
    assert module.FIGURE == ROOT / "docs" / "figures" / "go1_deadlock.png"
    figure = tmp_path / "deadlock.png"
    module.main([str(figure), "--timeout", "0.6", "--window", "0.5"])
    out = capsys.readouterr().out
    for limit in ("6", "20"):
        assert re.search(rf"^yaw-rate limit {limit} rad/s\^2: \w+ at {FLOAT} s$", out, re.M), out
    check_png(figure, least=(600, 900))


def test_lead_draws_a_row_per_case(smoke_model: Path, tmp_path: Path, capsys) -> None:
    module = script("lead")
    assert module.FIGURE == ROOT / "docs" / "figures" / "go1_lead.png"
    figure = tmp_path / "lead.png"
    cases = ["smooth:hard:3", *(["go1_slow:easy:12"] if HAS_GO1 else [])]  # the disc's tracker, the Go1
    module.main([str(figure), "--onnx", str(smoke_model), "--cases", *cases, "--timeout", "0.6"])
    out = capsys.readouterr().out
    for case in cases:
        assert re.search(rf"^{case} no lead: \w+ at {FLOAT} s$", out, re.M), out
        assert re.search(rf"^{case} lead [\d.]+ s: \w+ at {FLOAT} s$", out, re.M), out
    image = check_png(figure, least=(300 * len(cases), 900))
    assert (image.shape[0] > image.shape[1] / 2) == (len(cases) == 2)  # a row of panels per case


@pytest.mark.parametrize(
    ("name", "case", "options", "says"),
    [
        (
            "moving",
            "disc_boxdrop",
            ["--timeout", "2.5", "--drop", "1"],
            r"boxdrop scene 1, NVE/agile \+ ocr_speed_scan",
        ),
        (
            "family",
            "disc_maze_slippery",
            ["--timeout", "2.0", "--trial", "1"],
            r"slippery scene 1, NVE/agile \+ ocr",
        ),
    ],
)
def test_the_video_scripts_write_a_video_and_its_frame(
    smoke_model: Path, tmp_path: Path, capsys, name: str, case: str, options: list[str], says: str
) -> None:
    script(f"{name}_videos").main(
        [
            "--model",
            str(smoke_model),
            "--out",
            str(tmp_path),
            "--figures",
            str(tmp_path),
            "--cases",
            case,
            *options,
        ]
    )
    assert (tmp_path / f"{case}.mp4").stat().st_size > 10_000
    check_png(tmp_path / f"{name}_{case}.png", least=(400, 1000))
    assert re.search(rf"{case}: {says}: \w+ after {FLOAT} s", capsys.readouterr().out)


def test_speed_limit_wall_prints_each_wall_and_setting(smoke_model: Path, capsys) -> None:
    script("speed_limit_wall").main(["--onnx", str(smoke_model), "--walls", "1.0"])
    out = capsys.readouterr().out
    assert re.search(
        rf"^wall at 1 m, whole box: \d+ of 100 steps with v > 0.1 m/s, largest v {FLOAT} m/s$", out, re.M
    )
    limited = re.search(
        r"^wall at 1 m, speed limit 1 x nominal, floor 0.2 m/s: .* largest v (\S+) m/s$", out, re.M
    )
    assert limited and float(limited.group(1)) <= 0.2, out  # the cap holds in the closed loop


def test_bag_example_draws_the_report_of_a_drive_through_the_filter(
    smoke_model: Path, tmp_path: Path
) -> None:
    figure, results = tmp_path / "bag.png", tmp_path / "bag"
    script("bag_example").main(
        [str(figure), "--results", str(results), "--onnx", str(smoke_model), "--timeout", "2"]
    )
    check_png(figure)
    report = (results / "report.md").read_text()
    assert "360 rays from -2.356 rad" in report and "| steps intervening |" in report
    assert '"rays": 360' in (results / "drive.json").read_text()
