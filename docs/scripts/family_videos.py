"""Videos of one OCR episode per hand-designed scene family, and a frame of each for the docs.

    python docs/scripts/family_videos.py --out artifacts/videos

Each episode is scene ``--trial`` of a family's variant run as the benchmark runs it
(``sim.benchmark.spec.BenchmarkSpec.episodes``): the slippery maze on the disc and the Go1, the two
turns, the dead end and a corridor on the disc, heavy pushes on the disc and the Go1, and bumps on
the Go1. It writes ``<out>/<name>.mp4`` and ``docs/figures/family_<name>.png``, the video's frame at
the robot's closest approach to anything.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from ocr_vn.runtime import ValueFunction  # noqa: E402
from sim.benchmark.replay import film_scene  # noqa: E402

# name -> (family, variant, planner, policy, filter, timeout s as the family's preset)
CASES = {
    "disc_maze_slippery": ("maze", "slippery", "NVE", "agile", "ocr", 40.0),
    "disc_turns": ("indoor", "turns", "PS", "agile", "ocr", 40.0),
    "disc_deadend": ("indoor", "deadend", "PS", "agile", "ocr_no_cal", 40.0),
    "disc_corridor": ("indoor", "corridor", "PS", "agile", "ocr", 40.0),
    "disc_push_heavy": ("push", "heavy", "NVE", "agile", "ocr", 60.0),
    "go1_maze_slippery": ("maze", "slippery", "NVE", "go1", "ocr", 40.0),
    "go1_push_light": ("push", "light", "NVE", "go1", "ocr", 60.0),
    "go1_rough": ("rough", "bumps", "NVE", "go1", "ocr", 60.0),
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=ROOT / "artifacts" / "export" / "ocr_vn.onnx")
    parser.add_argument("--out", type=Path, default=ROOT / "artifacts" / "videos")
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures")
    parser.add_argument("--trial", type=int, default=0, help="the scene's index in its variant")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    parser.add_argument("--timeout", type=float, help="s per episode (default: the family preset's)")
    args = parser.parse_args(argv)
    value_function = ValueFunction.load(args.model, batch_invariant=True)
    for name in args.cases:
        family, variant, planner, policy, name_, timeout = CASES[name]
        video, frame = args.out / f"{name}.mp4", args.figures / f"family_{name}.png"
        result = film_scene(
            value_function, str(args.model), (family, variant, args.trial), (planner, policy, name_),
            args.timeout or timeout, video, frame,
        )  # fmt: skip
        print(
            f"{name}: {variant} scene {args.trial}, {planner}/{policy} + {name_}: {result.outcome} after "
            f"{result.duration:.1f} s, least clearance {result.clearance.min():.2f} m; {video}, {frame}"
        )


if __name__ == "__main__":
    main()
