"""``python -m ocr_node --model artifacts/export/ocr_vn.onnx``: the safety filter as an LCM process.

Subscribes LIDAR_SCAN (``scan_t``), ROBOT_STATE (``pose_t``) and NOMINAL_COMMAND (``twist_t``),
publishes SAFE_COMMAND (``twist_t``) and SAFETY_STATUS (``status_t``) at the control rate (see
``ocr_node.loop``). Every name, limit and the filter's settings are options; ``--help`` lists them.
Stamps are microseconds on the robot's clock, which the node reads as ``time.time()``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import lcm

from ocr_node.loop import Channels, NodeLoop
from ocr_node.node import CONTROL_RATE, Limits, SafetyNode
from ocr_vn.runtime import MODES, OBJECTIVES, MetadataError, SpeedLimit, ValueFunction
from ocr_vn.runtime.obstacle_motion import ConfiguredSpeed, ObstacleSpeed, ScanMotionEstimator
from ocr_vn.runtime.profiles import PROFILES, robot_profile
from ocr_vn.spec import ControlBox

log = logging.getLogger("ocr_node")


def add_node_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the node itself: model, filter, rate, limits, channels."""
    parser.add_argument("--model", type=Path, default=Path("artifacts/export/ocr_vn.onnx"))
    parser.add_argument("--rate", type=float, default=CONTROL_RATE, help="Hz, the control rate")
    parser.add_argument("--mode", choices=MODES, default="ocr")
    parser.add_argument("--objective", choices=OBJECTIVES, default="paper")
    parser.add_argument("--delta", type=float, help="m, overrides the calibrated level")
    parser.add_argument(
        "--profile", choices=sorted(PROFILES),
        help="the box and lead of a low-level policy as the benchmark ran it (ocr_vn.runtime.profiles); "
        "--box and --lead override it",
    )  # fmt: skip
    parser.add_argument(
        "--box", type=float, nargs=4, metavar=("V_MIN", "V_MAX", "W_MIN", "W_MAX"),
        help="the twists the robot tracks (m/s, rad/s), inside the model's; default the profile's, "
        "else the model's",
    )  # fmt: skip
    parser.add_argument(
        "--lead", type=float,
        help="s, how far ahead the filter queries the value: about how late the robot follows a "
        "new command; default the profile's, else 0",
    )  # fmt: skip
    parser.add_argument(
        "--speed-limit", type=float, nargs=2, metavar=("SHARE", "FLOOR"),
        help="an intervention's forward speed is at most SHARE x the nominal's, never under FLOOR (m/s), "
        "for example 1 0.2; default: the whole box, as eq. 16 (docs/decisions/speed-limit.md)",
    )  # fmt: skip
    parser.add_argument(
        "--obstacle-motion", choices=("off", "bound", "scan"), default="off",
        help="moving obstacles: off (they stand still), bound (add --obstacle-speed to dbar_xy) or scan "
        "(add the speed estimated from consecutive scans); docs/decisions/moving-obstacles.md",
    )  # fmt: skip
    parser.add_argument(
        "--obstacle-speed", type=float, default=0.8, help="m/s, the fastest obstacle that bound plans for"
    )
    parser.add_argument(
        "--obstacle-window", type=float, default=0.5, help="s, how long scan holds its largest scan's speed"
    )
    defaults = Limits()
    for name, help_text in (
        ("scan", "s, an older scan stops the robot"),
        ("pose", "s, an older pose stops the robot"),
        ("nominal", "s, an older nominal twist reads as zero"),
        ("future", "s, a stamp further ahead of the node's clock counts as stale"),
    ):
        parser.add_argument(f"--max-{name}-age", type=float, default=getattr(defaults, name), help=help_text)
    for name, default in vars(Channels()).items():
        parser.add_argument(f"--{name}-channel", default=default)


def obstacle_motion(args: argparse.Namespace, value_function: ValueFunction) -> ObstacleSpeed | None:
    """The moving obstacles' speed of ``--obstacle-motion`` (None: off)."""
    if args.obstacle_motion == "bound":
        return ConfiguredSpeed(args.obstacle_speed)
    if args.obstacle_motion == "scan":
        return ScanMotionEstimator(value_function.spec.lidar, window_time=args.obstacle_window)
    return None


def node_of(args: argparse.Namespace) -> tuple[SafetyNode, Channels]:
    """The node and channel names of parsed options; exits with a clear message on a bad model."""
    if not args.rate > 0:
        sys.exit(f"--rate must be positive (Hz), got {args.rate}")
    try:
        value_function = ValueFunction.load(args.model)
        profile = None if args.profile is None else robot_profile(args.profile)
        box = None if profile is None else profile.box
        if args.box is not None:
            box = ControlBox(v=tuple(args.box[:2]), w=tuple(args.box[2:]))
        lead = args.lead if args.lead is not None else (0.0 if profile is None else profile.lead)
        limits = Limits(args.max_scan_age, args.max_pose_age, args.max_nominal_age, args.max_future_age)
        speed_limit = None if args.speed_limit is None else SpeedLimit(*args.speed_limit)
        node = SafetyNode.from_model(
            value_function, 1 / args.rate, args.mode, args.objective, args.delta, box, limits, lead,
            speed_limit, obstacle_motion(args, value_function),
        )  # fmt: skip
    except (FileNotFoundError, MetadataError, ValueError) as err:
        sys.exit(f"ocr_node: {err}")
    channels = Channels(*(getattr(args, f"{name}_channel") for name in vars(Channels())))
    lidar = node.lidar
    log.info(
        "model %s: %d rays from -pi, ranges [%g, %g] m, sensor at %s m; delta %.4f m; box v %s, w %s; "
        "%.0f Hz; limits %s; %s; obstacle motion %s",
        args.model, lidar.num_rays, lidar.min_range, lidar.max_range, lidar.mounting_offset,
        node.filter.delta, node.box.v, node.box.w, args.rate, node.limits, speed_limit or "no speed limit",
        args.obstacle_motion,
    )  # fmt: skip
    return node, channels


def publishing_provider(url: str) -> lcm.LCM:
    """The LCM object of ``url``; exits with a clear message when it cannot publish the node's outputs."""
    parts = urlsplit(url)
    if parts.scheme == "file" and parse_qs(parts.query).get("mode", ["r"])[-1] not in ("w", "a"):
        sys.exit(
            f"ocr_node: --lcm-url {url} is LCM's file provider reading a log, which cannot publish the "
            f"safe twist: replay a log with `python -m ocr_node.replay {parts.path or 'LOG'}`, or run on a "
            "provider that publishes (udpm://, the default; memq:// in one process)"
        )
    try:
        return lcm.LCM(url)
    except RuntimeError:  # LCM says only "Couldn't create LCM"
        sys.exit(
            f"ocr_node: no LCM provider for --lcm-url {url!r} (expected udpm://GROUP:PORT?ttl=N, memq://, "
            "tcpq://HOST:PORT or file://PATH?mode=w; see LCM's stderr above)"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m ocr_node", description=__doc__.splitlines()[0])
    add_node_arguments(parser)
    parser.add_argument("--lcm-url", default="", help="LCM provider (default: LCM's, udpm multicast)")
    parser.add_argument("--duration", type=float, help="s to run (default: until interrupted)")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    node, channels = node_of(args)
    loop = NodeLoop(node, publishing_provider(args.lcm_url), channels=channels)
    log.info("listening on %s, %s, %s", channels.scan, channels.pose, channels.nominal)
    try:
        loop.spin(args.duration)
    except KeyboardInterrupt:
        pass
    log.info(
        "%d steps, %d scans refused, %d stamps refused", loop.steps, node.rejected_scans, loop.refused_stamps
    )


if __name__ == "__main__":
    main()
