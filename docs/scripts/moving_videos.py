"""Videos of moving-obstacle episodes, and a frame of each for the docs.

    python docs/scripts/moving_videos.py --out artifacts/videos

Each episode is one scene of the benchmark's ``moving`` family run as the benchmark runs it
(``sim.benchmark.spec.BenchmarkSpec.episodes``): people on the disc, the box drop on the disc and
on the Go1. It writes ``<out>/<name>.mp4`` and ``docs/figures/moving_<name>.png``, the video's
frame at the robot's closest approach to anything.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from ocr_vn.runtime import ValueFunction  # noqa: E402
from sim.benchmark.replay import film_scene  # noqa: E402

CASES = {
    "disc_people": ("people", "agile"),
    "disc_boxdrop": ("boxdrop", "agile"),
    "go1_boxdrop": ("boxdrop", "go1"),
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=ROOT / "artifacts" / "export" / "ocr_vn.onnx")
    parser.add_argument("--out", type=Path, default=ROOT / "artifacts" / "videos")
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures")
    parser.add_argument("--people", type=int, default=0, help="the people scene's index")
    parser.add_argument("--drop", type=int, default=0, help="the box drop scene's index")
    parser.add_argument("--filter", default="ocr_speed_scan")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    parser.add_argument("--timeout", type=float, default=60.0, help="s per episode, the benchmark's")
    args = parser.parse_args(argv)
    value_function = ValueFunction.load(args.model, batch_invariant=True)
    for name in args.cases:
        variant, policy = CASES[name]
        trial = args.people if variant == "people" else args.drop
        video, frame = args.out / f"{name}.mp4", args.figures / f"moving_{name}.png"
        result = film_scene(
            value_function, str(args.model), ("moving", variant, trial), ("NVE", policy, args.filter),
            args.timeout, video, frame,
        )  # fmt: skip
        print(
            f"{name}: {variant} scene {trial}, NVE/{policy} + {args.filter}: {result.outcome} after "
            f"{result.duration:.1f} s, least clearance {result.clearance.min():.2f} m; {video}, {frame}"
        )


if __name__ == "__main__":
    main()
