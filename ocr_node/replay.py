"""Event logs through the node: record, replay, and the figures of a replay; ``python -m ocr_node.replay``.

Logs are LCM event logs, the format ``lcm-logger`` writes and ``lcm-logplayer`` plays.
``EventRecorder`` writes one from an LCM object in the caller's time (an episode's, in
simulation). ``replay_log`` feeds a log's scans, poses and nominal twists through a node with
LCM's file provider (``file://...?speed=0``: as fast as it goes, the node's time being the stamps,
so the node steps as it did live) and collects what it publishes.

``replay_figures`` measures a replay as a collision monitor's replays are measured. An obstacle is
*in view* at a step when the latest scan has a reading under ``near`` within ``front`` of the
heading; it *appears* at the first such scan and *clears* at the first scan after without one
(it left, or the robot got past it). A *stop* is a run of steps whose safe v is at most
``stop_speed`` while the nominal asks for more.

- time to stop: from an appearance (the scan's stamp) to the first safe twist with
  v <= ``stop_speed`` (NaN when the robot did not stop before it cleared);
- time to intervene: from an appearance to the first step that changed the nominal twist;
- time to resume: from a clearance to the first step that passes the nominal twist again (the
  filter inactive, no fail-safe);
- false stops: stops by the filter (no fail-safe) that began with no obstacle in view;
- fail-safe stops: stops whose status says a fail-safe stopped the robot, by reason.
"""

from __future__ import annotations

import argparse
import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import lcm
import numpy as np

from ocr_node.loop import Channels, NodeLoop, decode
from ocr_node.node import STOPS, SafetyNode
from ocr_node.ocr_lcm import scan_t, status_t, twist_t

FLAG_NAMES = {
    getattr(status_t, name): name
    for name in ("NO_SCAN", "SCAN_STALE", "SCAN_REJECTED", "NO_POSE", "POSE_STALE", "POSE_INVALID")
}


class EventRecorder:
    """Writes every message on ``lc`` to an event log, stamped by ``clock`` (microseconds)."""

    def __init__(self, lc: lcm.LCM, path: Path | str, clock: Callable[[], int]):
        self.log = lcm.EventLog(str(path), "w", overwrite=True)
        self.clock = clock
        self._subscription = lc.subscribe(".*", self._write)
        self._lc = lc

    def _write(self, channel: str, data: bytes) -> None:
        self.log.write_event(self.clock(), channel, data)

    def close(self) -> None:
        self._lc.unsubscribe(self._subscription)
        self.log.close()


@dataclass
class Outputs:
    """What a node published: ``twists`` and ``statuses``, one per step in order, and optionally
    an event log of them (stamped with the step's time)."""

    channels: Channels
    twists: list[twist_t] = field(default_factory=list)
    statuses: list[status_t] = field(default_factory=list)
    log: lcm.EventLog | None = None
    refused_stamps: int = 0

    def publish(self, channel: str, data: bytes) -> None:
        """What ``NodeLoop`` calls to publish."""
        if channel == self.channels.safe:
            self.twists.append(twist_t.decode(data))
            stamp = self.twists[-1].utime
        else:
            self.statuses.append(status_t.decode(data))
            stamp = self.statuses[-1].utime
        if self.log is not None:
            self.log.write_event(stamp, channel, data)


SYNC_WORD = bytes.fromhex("EDA1DA01")  # the first 4 bytes of every event of an LCM event log


def file_provider(path: Path | str) -> lcm.LCM:
    """LCM's file provider reading the event log at ``path`` as fast as it goes.

    Raises:
        ValueError: ``path`` is not an LCM event log.
    """
    with open(path, "rb") as file:
        start = file.read(len(SYNC_WORD))
    if start != SYNC_WORD:
        found = f"0x{start.hex().upper()}" if start else "nothing (it is empty)"
        raise ValueError(
            f"{path} is not an LCM event log (lcm-logger's format): its events begin with the sync word "
            f"0x{SYNC_WORD.hex().upper()}, the file with {found}"
        )
    try:
        return lcm.LCM(f"file://{quote(str(Path(path).resolve()))}?speed=0")
    except RuntimeError as err:  # LCM says only "Couldn't create LCM"
        raise ValueError(
            f"{path} is not a readable LCM event log: its first event is cut or corrupt"
        ) from err


def replay_log(
    path: Path | str, node: SafetyNode, channels: Channels | None = None, out: Path | str | None = None
) -> Outputs:
    """Replays the log at ``path`` through ``node`` (in message time); ``out`` also writes the
    node's outputs as an event log."""
    channels = channels or Channels()
    outputs = Outputs(channels, log=None if out is None else lcm.EventLog(str(out), "w", overwrite=True))
    loop = NodeLoop(node, file_provider(path), out=outputs, channels=channels, clock=None)
    loop.replay()
    outputs.refused_stamps = loop.refused_stamps
    if outputs.log is not None:
        outputs.log.close()
    return outputs


def read_scans(path: Path | str, channel: str = Channels.scan) -> list[scan_t]:
    """The scans of an event log that decode as ``scan_t``, in log order (the node refuses the others)."""
    scans = (decode(scan_t, event.data) for event in lcm.EventLog(str(path)) if event.channel == channel)
    return [scan for scan in scans if scan is not None]


@dataclass(frozen=True)
class ReplayFigures:
    """The figures of one replay (see the module docstring); times in s, one per event."""

    time_to_stop: list[float]
    time_to_intervene: list[float]
    time_to_resume: list[float]
    false_stops: int
    fail_safe_stops: dict[str, int]
    steps: int


def in_view(scan: scan_t, near: float, front: float) -> bool:
    """Whether ``scan`` has a reading under ``near`` m within ``front`` rad of the heading."""
    bearings = np.abs(scan.angle_min + scan.angle_increment * np.arange(scan.num_ranges))
    ranges = np.asarray(scan.ranges)
    return bool(np.any((ranges < near) & (np.minimum(bearings, 2 * np.pi - bearings) <= front)))


def replay_figures(
    scans: list[scan_t],
    outputs: Outputs,
    near: float = 2.0,
    front: float = math.pi / 2,
    stop_speed: float = 0.05,
) -> ReplayFigures:
    """The figures of a replay from the log's scans and the node's outputs (see the module docstring)."""
    scans = sorted(scans, key=lambda s: s.utime)
    stamps = np.array([s.utime for s in scans])
    seen = [in_view(s, near, front) for s in scans]
    stops, intervene, resume, false_stops = [], [], [], 0
    fail_safe: Counter[str] = Counter()
    pending_stop = pending_intervene = pending_resume = None  # the event's time (us) while waiting
    was_in_view, was_stopped = False, False
    for twist, status in zip(outputs.twists, outputs.statuses, strict=True):
        latest = int(np.searchsorted(stamps, twist.utime, side="right")) - 1
        view = latest >= 0 and seen[latest]
        if view and not was_in_view:
            pending_stop = pending_intervene = int(stamps[latest])
            pending_resume = None
        elif was_in_view and not view:
            _unmet(pending_stop, stops)
            _unmet(pending_intervene, intervene)
            pending_stop = pending_intervene = None
            pending_resume = int(stamps[latest]) if latest >= 0 else twist.utime
        was_in_view = view
        asked = status.nominal[0] > stop_speed
        stopped = asked and twist.v <= stop_speed
        changed = status.active or status.stopped
        if stopped and not was_stopped:
            if status.faults & STOPS:
                fail_safe["+".join(n for f, n in FLAG_NAMES.items() if status.faults & f)] += 1
            elif not view:
                false_stops += 1
        was_stopped = stopped
        if pending_stop is not None and twist.v <= stop_speed:
            stops.append((twist.utime - pending_stop) * 1e-6)
            pending_stop = None
        if pending_intervene is not None and changed:
            intervene.append((twist.utime - pending_intervene) * 1e-6)
            pending_intervene = None
        if pending_resume is not None and not changed:
            resume.append((twist.utime - pending_resume) * 1e-6)
            pending_resume = None
    for pending, times in ((pending_stop, stops), (pending_intervene, intervene), (pending_resume, resume)):
        _unmet(pending, times)
    return ReplayFigures(stops, intervene, resume, false_stops, dict(fail_safe), len(outputs.twists))


def _unmet(pending: int | None, times: list[float]) -> None:
    """An event still waiting when its window closed reads NaN."""
    if pending is not None:
        times.append(math.nan)


def main() -> None:
    from ocr_node.__main__ import add_node_arguments, node_of

    parser = argparse.ArgumentParser(
        prog="python -m ocr_node.replay", description="Replays an LCM event log through the safety node."
    )
    parser.add_argument("log", type=Path, help="the event log (lcm-logger's format)")
    parser.add_argument("--out", type=Path, help="also write the node's outputs as an event log")
    parser.add_argument(
        "--near", type=float, default=2.0, help="m: a reading under it is an obstacle in view"
    )
    parser.add_argument("--stop-speed", type=float, default=0.05, help="m/s: at most this is a stop")
    add_node_arguments(parser)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if not args.log.is_file():
        parser.error(f"no event log at {args.log}")
    node, channels = node_of(args)
    try:
        outputs = replay_log(args.log, node, channels, args.out)
    except ValueError as err:
        parser.exit(1, f"ocr_node.replay: {err}\n")
    figures = replay_figures(
        read_scans(args.log, channels.scan), outputs, args.near, stop_speed=args.stop_speed
    )
    print(f"{figures.steps} steps replayed from {args.log}")
    for name in ("time_to_stop", "time_to_intervene", "time_to_resume"):
        values = getattr(figures, name)
        print(f"  {name:18s}: {', '.join(f'{v:.3f} s' for v in values) or 'no event'}")
    print(f"  false stops       : {figures.false_stops}")
    print(f"  fail-safe stops   : {figures.fail_safe_stops or 'none'}")
    print(f"  scans refused     : {node.rejected_scans}")
    print(f"  stamps refused    : {outputs.refused_stamps}")


if __name__ == "__main__":
    main()
