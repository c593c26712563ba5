"""The source tree's shape: no import cycle among the project's modules, and sim/'s rooms import one way.

Imports are read from the syntax tree, so those inside functions and under ``TYPE_CHECKING`` count
as much as the ones at the top of a file.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("data", "ocr_vn", "calibration", "export", "sim", "ocr_node")
# sim/'s rooms, lowest first: a module may import its own room and the rooms before it, never after
SIM_ROOMS = (
    ("sim.movers", "sim.arena", "sim.filter_settings", "sim.types", "sim.native"),
    ("sim.abs_baseline.features", "sim.abs_baseline.runtime"),  # read by sim.planners and sim.filters
    ("sim.lidar", "sim.planners", "sim.robots", "sim.filters"),
    ("sim.episode",),
    ("sim.viz",),
    ("sim.benchmark", "sim.apps"),
    ("sim.abs_baseline",),  # its environment and trainer run the benchmark's episodes and scenes
)


def project_modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the project's packages (packages as their __init__)."""
    modules = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The project modules that ``path`` (module ``name``) imports anywhere in its body."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    [*package.split(".")[: len(package.split(".")) - node.level + 1], base]
                ).strip(".")
            # `from a import b` imports the module a.b where there is one, else a name of a
            targets = [
                f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names
            ]
        else:
            continue
        found.update(t for t in targets if t in modules and t != name)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: imports(path, name, modules) for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules (first = last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                return [*path[path.index(target) :], target]
            if target not in state and (cycle := visit(target, [*path, target])):
                return cycle
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start, [start])):
            return cycle
    return None


def room(module: str) -> int | None:
    for level, names in enumerate(SIM_ROOMS):
        if any(module == n or module.startswith(n + ".") for n in names):
            return level
    return None


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_import_graph_reads_imports_in_functions_and_under_type_checking() -> None:
    graph = import_graph()
    assert "sim.types" in graph["sim.episode"] and "sim.robots.disc" in graph["sim.robots"]
    assert len(graph) > 60


def test_no_import_cycle_among_the_projects_modules() -> None:
    assert find_cycle(import_graph()) is None


def test_every_sim_module_belongs_to_a_room_and_imports_only_its_own_or_earlier_rooms() -> None:
    graph = import_graph()
    sim_modules = [m for m in graph if m.startswith("sim.")]
    assert [m for m in sim_modules if room(m) is None] == []
    upward = [(m, t) for m in sim_modules for t in graph[m] if t.startswith("sim.") and room(t) > room(m)]
    assert upward == []
