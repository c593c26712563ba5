"""The packaging: every third-party import declared, the lock and the Makefile in step, and the robot
install (`pip install '.[robot]'`) working in a fresh venv without torch, jax, mujoco or lightning.

Imports are read from the syntax tree of every Python file git knows (tracked, or new and not
ignored), those inside functions included: a lazy import is as much a dependency as a top-level one.
"""

from __future__ import annotations

import ast
import functools
import json
import os
import re
import subprocess
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import lcm
import numpy as np
import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from ocr_node.link import RobotLink
from ocr_node.loop import Channels, NodeLoop
from ocr_node.node import SafetyNode
from ocr_node.ocr_lcm import status_t
from ocr_node.replay import EventRecorder
from ocr_vn.runtime import ValueFunction
from ocr_vn.spec import LidarSpec

ROOT = Path(__file__).resolve().parents[1]
PROJECT = "ocr-filter"
HEAVY = ("torch", "jax", "mujoco", "lightning")  # what the robot install must leave out


def project_files(pattern: str = "*") -> list[Path]:
    """The files of a clone of the working tree: tracked (and not deleted) or new and not ignored."""
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z", pattern],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return [ROOT / name for name in listed.split("\0") if name and (ROOT / name).is_file()]


@functools.cache
def project_names() -> frozenset[str]:
    """The top-level names the project's own files import each other by: packages and root modules."""
    return frozenset(p.relative_to(ROOT).parts[0].removesuffix(".py") for p in project_files("*.py"))


def third_party_imports(path: Path) -> set[str]:
    """The top-level names of the absolute imports in ``path`` that are neither the standard
    library's nor the project's (its packages, or a module beside ``path``, as a script sees it)."""
    local = project_names() | {p.stem for p in path.parent.iterdir()}
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names - local - set(sys.stdlib_module_names)


def requirements() -> dict[str, list[Requirement]]:
    """pyproject.toml's requirements by extra ("" for the base dependencies), self-references left out."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    groups = {"": project["dependencies"], **project["optional-dependencies"]}
    return {
        extra: [r for r in map(Requirement, reqs) if canonicalize_name(r.name) != PROJECT]
        for extra, reqs in groups.items()
    }


def lock_pins() -> dict[str, str]:
    """requirements.lock as canonical name -> pinned version."""
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[canonicalize_name(name)] = version
    return pins


def test_every_third_party_import_is_declared_in_pyproject() -> None:
    """Each import is mapped to the installed distributions that provide it (``yaml`` -> PyYAML,
    ``hydra`` -> hydra-core, ``PIL`` -> pillow); one of them must be a declared requirement."""
    declared = {canonicalize_name(r.name) for reqs in requirements().values() for r in reqs}
    providers = packages_distributions()
    undeclared = []
    for path in project_files("*.py"):
        for name in sorted(third_party_imports(path)):
            dists = {canonicalize_name(d) for d in providers.get(name, [])}
            if not dists & declared:
                where = ", ".join(sorted(dists)) or "no installed distribution"
                undeclared.append(f"{path.relative_to(ROOT)} imports {name} ({where})")
    assert len(project_files("*.py")) > 100
    assert undeclared == [], "declare these in pyproject.toml:\n" + "\n".join(undeclared)


def test_the_import_reader_sees_lazy_imports_and_leaves_out_local_ones() -> None:
    assert "imageio_ffmpeg" in third_party_imports(ROOT / "sim" / "viz" / "video.py")  # in a function
    assert "jax" not in third_party_imports(ROOT / "sim" / "filters" / "grids.py")  # via data.solve
    assert third_party_imports(ROOT / "ocr_vn" / "runtime" / "value_function.py") == {"numpy", "onnxruntime"}
    bench = third_party_imports(ROOT / "bench" / "bench_filter.py")
    assert "timing" not in bench and "cvxpy" in bench  # timing.py lies beside it


def test_the_base_install_is_the_robot_runtime() -> None:
    groups = requirements()
    assert {canonicalize_name(r.name) for r in groups[""]} == {"numpy", "onnxruntime"}
    assert [r.name for r in groups["robot"]] == ["lcm"]


def test_the_lock_pins_every_declared_requirement_at_a_version_it_admits() -> None:
    pins = lock_pins()
    wrong = [
        f"{r} ({extra or 'base'}): locked at {pins.get(canonicalize_name(r.name), 'nothing')}"
        for extra, reqs in requirements().items()
        for r in reqs
        if canonicalize_name(r.name) not in pins
        or not r.specifier.contains(pins[canonicalize_name(r.name)], prereleases=True)
    ]
    assert wrong == [], "regenerate requirements.lock (make lock), or fix pyproject.toml"


def test_the_makefiles_pins_are_the_locks_and_torchs_is_the_train_extras() -> None:
    makefile = (ROOT / "Makefile").read_text()
    pins = dict(re.findall(r"pip install .*?\s([\w.-]+)==(\S+)", makefile))
    assert set(pins) == {"torch", "playground"}
    lock = lock_pins()
    assert {name: lock[canonicalize_name(name)] for name in pins} == pins
    (torch,) = [r for r in requirements()["train"] if r.name == "torch"]
    assert str(torch.specifier) == f"=={pins['torch']}"


def record_drive(model: Path, path: Path) -> None:
    """A 3 s drive at 0.5 m/s through a live node, every message recorded as lcm-logger would: 50 Hz
    poses and nominal twists, 10 Hz scans with an obstacle 1 m ahead from 0.4 to 0.8 s (the filter
    acts) and none from 1.6 to 2.2 s (a fail-safe stop)."""
    lidar, period = LidarSpec(), 20_000  # us
    lc = lcm.LCM("memq://")
    clock = {"now": 0}
    recorder = EventRecorder(lc, path, lambda: clock["now"])
    NodeLoop(SafetyNode.from_model(ValueFunction.load(model)), lc, clock=None)
    link = RobotLink(lc, lidar)
    for i in range(150):
        clock["now"] = now = i * period
        t = now / 1e6
        if i % 5 == 0 and not 1.6 <= t < 2.2:
            ranges = np.full(lidar.num_rays, lidar.max_range)
            ranges[lidar.num_rays // 2] = 1.0 if 0.4 <= t < 0.8 else lidar.max_range  # straight ahead
            link.send_scan(now, ranges)
        link.send_nominal(now, np.array([0.5, 0.0]))
        link.send_pose(now, np.array([0.5 * t, 0.0, 0.0]))
        link.wait(now)
    recorder.close()


def run(command: list[str | Path], cwd: Path) -> subprocess.CompletedProcess:
    """``command`` in ``cwd`` with no PYTHONPATH, so a venv sees only what is installed in it."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, f"{command} failed:\n{result.stdout}\n{result.stderr}"
    return result


def venv_size(path: Path) -> str:
    return subprocess.run(["du", "-sh", path], capture_output=True, text=True, check=True).stdout.split()[0]


@pytest.mark.slow
def test_the_robot_install_runs_the_node_and_replays_a_log_without_torch(
    smoke_model: Path, tmp_path: Path
) -> None:
    """`pip install '.[robot]'` (at the lock's versions) from a copy of the working tree into a
    fresh venv: the heavy stacks are absent, and the node's replay there publishes the same safe
    twists as the live node here."""
    source = tmp_path / "src"  # a copy, so that the build's build/ and egg-info stay out of the tree
    for path in project_files():
        target = source / path.relative_to(ROOT)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(path.read_bytes())
    venv = tmp_path / "robot"
    run([sys.executable, "-m", "venv", venv], tmp_path)
    python = venv / "bin" / "python"
    lock = ROOT / "requirements.lock"
    run([python, "-m", "pip", "install", "--quiet", "-c", lock, f"{source}[robot]"], tmp_path)

    probe = (
        "import importlib.util, json, ocr_node, ocr_vn.runtime, ocr_vn.spec; "
        f"print(json.dumps([ocr_node.__file__, [m for m in {HEAVY!r} if importlib.util.find_spec(m)]]))"
    )
    where, heavy = json.loads(run([python, "-c", probe], tmp_path).stdout)
    assert Path(where).is_relative_to(venv) and heavy == []
    usage = run([python, "-m", "ocr_node", "--help"], tmp_path).stdout
    assert usage.startswith("usage: python -m ocr_node ")

    log, out = tmp_path / "drive.lcmlog", tmp_path / "replayed.lcmlog"
    record_drive(smoke_model, log)
    channels = Channels()
    live = [e.data for e in lcm.EventLog(str(log)) if e.channel == channels.safe]
    statuses = [status_t.decode(e.data) for e in lcm.EventLog(str(log)) if e.channel == channels.status]
    assert len(live) == 150
    assert any(s.active and not s.faults for s in statuses)  # the twists compared include the filter's
    replay = run([python, "-m", "ocr_node.replay", "--model", smoke_model, log, "--out", out], tmp_path)
    assert f"150 steps replayed from {log}" in replay.stdout
    assert "fail-safe stops   : {'SCAN_STALE': 1}" in replay.stdout
    replayed = [e.data for e in lcm.EventLog(str(out)) if e.channel == channels.safe]
    assert replayed == live
    print(f"robot venv {venv_size(venv)}, this venv ({sys.prefix}) {venv_size(Path(sys.prefix))}")
