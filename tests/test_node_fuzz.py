"""The node under hostile input, fuzzed through its real code path: a ``NodeLoop`` on memq:// in
message time, fed raw bytes on its channels as a robot's drivers would publish them.

Each case is a few steps of a good 50 Hz stream (a scan every fifth step, a nominal twist and a
pose every step) and then one hostile event (half the time in place of the good message of
its input at the next step): random bytes, a truncated or oversized message, NaN,
infinite or huge fields, a stamp that is zero, in nanoseconds, in the future or the far past,
a burst or a gap on one channel or on all, reordered messages, a whole step stamped in
nanoseconds. After every message the properties are checked (``Harness.check``): nothing
raises, the work per message is bounded and nothing held grows, every twist is finite and inside
the box, the twist is zero whenever the good scan or pose is stale, and once every channel had a
good message after its hostile one, a control period later the stream is clean again. Seeded:
the same cases every run.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import lcm
import numpy as np
import pytest

from ocr_node.link import pose_message, scan_message, twist_message
from ocr_node.loop import MAX_UTIME, Channels, NodeLoop
from ocr_node.node import POSE_HISTORY, Limits, SafetyNode
from ocr_node.ocr_lcm import status_t, twist_t
from ocr_vn.runtime import ValueFunction

PERIOD = 20_000  # us
CHANNELS = Channels()
INPUTS = ("scan", "nominal", "pose")
SCAN = np.full(100, 10.0)  # an open floor: a clean step has no fault at all
NOMINAL = np.array([0.8, 0.1])
EVENTS = (
    "bytes", "truncated", "oversized", "nonfinite", "stamp", "burst", "gap", "gap_all", "reorder",
    "step_in_nanoseconds",
)  # fmt: skip


@pytest.fixture(scope="module")
def value_function(smoke_model: Path) -> ValueFunction:
    return ValueFunction.load(smoke_model)


class Harness:
    """A node on memq:// in message time, the good stream's state, and the checks of every output."""

    def __init__(self, value_function: ValueFunction, rng: np.random.Generator):
        self.rng, self.lidar = rng, value_function.spec.lidar
        self.lc = lcm.LCM("memq://")
        self.node = SafetyNode.from_model(value_function)
        self.loop = NodeLoop(self.node, self.lc, clock=None)
        self.limits: Limits = self.node.limits
        self.box = self.node.box
        self.outputs: list[tuple[twist_t, status_t]] = []
        self._twist: twist_t | None = None
        self.lc.subscribe(CHANNELS.safe, lambda _, data: setattr(self, "_twist", twist_t.decode(data)))
        self.lc.subscribe(CHANNELS.status, lambda _, data: self._status(data))
        self.step = 0  # the good stream's step: its stamps are step * PERIOD
        # the latest good stamps per input (a catch-up step after a gap is older than the newest)
        self.good: dict[str, deque[int]] = {source: deque(maxlen=16) for source in INPUTS}
        # per input: a hostile message since its last good one, and when the stream must be clean (us)
        self.dirty: dict[str, bool] = dict.fromkeys(INPUTS, False)
        self.clean_from: dict[str, int] = dict.fromkeys(INPUTS, 0)
        self.messages = self.worst = 0
        self.faults_seen: set[int] = set()

    def _status(self, data: bytes) -> None:
        status = status_t.decode(data)
        assert self._twist is not None and self._twist.utime == status.utime
        self.outputs.append((self._twist, status))

    # the stream

    def good_message(self, source: str, stamp: int):
        if source == "scan":
            return scan_message(stamp, SCAN, self.lidar)
        if source == "nominal":
            return twist_message(stamp, NOMINAL)
        return pose_message(stamp, np.array([0.02 * stamp / PERIOD, 0.0, 0.0]))

    def send(self, source: str, data: bytes, good_stamp: int | None = None, fresh: int | None = None) -> None:
        """Publishes ``data`` on ``source``'s channel and checks every output it caused; a good
        message (``good_stamp``) sets the channel's recovery deadline when it was dirty; a hostile
        one the node still takes as its input stamped ``fresh`` (faulty readings) keeps it fresh."""
        if fresh is not None:
            self.good[source].append(fresh)
        if good_stamp is not None:
            self.good[source].append(good_stamp)
            if self.dirty[source]:
                self.dirty[source] = False
                self.clean_from[source] = good_stamp + PERIOD
        else:
            self.dirty[source] = True
            self.clean_from[source] = MAX_UTIME
        before = len(self.outputs)
        self.lc.publish(getattr(CHANNELS, source), data)
        while self.lc.handle_timeout(0) > 0:
            pass
        self.messages += 1
        caused = len(self.outputs) - before
        self.worst = max(self.worst, caused)
        assert caused <= 2 * (self.loop._catch_up + 2), f"{caused} steps for one message"
        for twist, status in self.outputs[before:]:
            self.check(twist, status)
        del self.outputs[:]  # the harness keeps nothing either
        assert len(self.node._poses) <= POSE_HISTORY and set(self.loop._reported) <= {"stop", *INPUTS}

    def send_good(self, source: str, stamp: int) -> None:
        self.send(source, self.good_message(source, stamp).encode(), good_stamp=stamp)

    def good_step(self, skip: tuple[str, ...] = (), order: list[str] | None = None) -> None:
        stamp = self.step * PERIOD
        for source in order or INPUTS:
            if source not in skip and (source != "scan" or self.step % 5 == 0):
                self.send_good(source, stamp)
        self.step += 1

    # the properties

    def check(self, twist: twist_t, status: status_t) -> None:
        v, w = twist.v, twist.w
        assert math.isfinite(v) and math.isfinite(w), (v, w, status.reason)
        assert self.box.v[0] <= v <= self.box.v[1] and self.box.w[0] <= w <= self.box.w[1], (v, w)
        self.faults_seen.add(status.faults)
        now = twist.utime
        latest = {s: max((t for t in self.good[s] if t <= now), default=None) for s in INPUTS}
        fresh = {
            source: latest[source] is not None and now - latest[source] <= limit * 1e6
            for source, limit in (
                ("scan", self.limits.scan), ("pose", self.limits.pose), ("nominal", self.limits.nominal),
            )
        }  # fmt: skip
        if not (fresh["scan"] and fresh["pose"]):
            assert (v, w) == (0.0, 0.0) and status.stopped, (now, latest, status.reason)
        elif all(now >= self.clean_from[s] and not self.dirty[s] for s in INPUTS) and fresh["nominal"]:
            assert status.faults == 0 and not status.stopped, (now, self.clean_from, status.reason)

    # the hostile events

    def hostile(self) -> str:
        """Sends one hostile event; returns the input it hit."""
        rng, event = self.rng, EVENTS[self.rng.integers(len(EVENTS))]
        source = INPUTS[rng.integers(3)]
        stamp = self.step * PERIOD
        if event == "bytes":
            self.send(source, rng.bytes(int(rng.integers(0, 600))))
        elif event == "truncated":
            data = self.good_message(source, stamp).encode()
            self.send(source, data[: int(rng.integers(0, len(data)))])
        elif event == "oversized":
            if source == "scan" and rng.random() < 0.5:
                data = scan_message(stamp, np.full(int(rng.integers(101, 20_000)), 5.0), self.lidar).encode()
            else:  # trailing junk: LCM decodes the message and ignores the rest, a good message
                data = self.good_message(source, stamp).encode() + rng.bytes(int(rng.integers(1, 5000)))
                self.send(source, data, good_stamp=stamp)
                return source
            self.send(source, data)
        elif event == "nonfinite":
            message = self.good_message(source, stamp)
            huge = 3e38 if source == "scan" else 1e300  # a scan's fields are float32
            bad = [math.nan, math.inf, -math.inf, huge, -huge][rng.integers(5)]
            fields = {
                "scan": ["angle_min", "angle_increment", "range_min", "range_max", "sensor_offset", "ranges"],
                "nominal": ["v", "w"],
                "pose": ["x", "y", "theta"],
            }[source]
            name = fields[rng.integers(len(fields))]
            if name in ("sensor_offset", "ranges"):
                values = list(getattr(message, name))
                values[rng.integers(len(values))] = bad
                setattr(message, name, values)
            else:
                setattr(message, name, bad)
            # a scan with faulty readings is a scan: the node uses it (the readings as the minimum range)
            self.send(source, message.encode(), fresh=stamp if name == "ranges" else None)
        elif event == "stamp":
            bad = [
                0, stamp * 1000 + 1, stamp + 1_000_000, stamp + 10**13, stamp - 10**13, -1,
                1_750_000_000_000_000_000, MAX_UTIME + 1, stamp + int(rng.integers(60_000, 10**7)),
            ][rng.integers(9)]  # fmt: skip
            self.send(source, self.good_message(source, bad).encode())
        elif event == "burst":  # a faster driver for a period: its stamps within the step
            count = int(rng.integers(2, 10))
            for i in range(count):
                self.send_good(source, stamp + i * PERIOD // count)
            self.step += 1
        elif event == "gap":  # one channel silent
            for _ in range(int(rng.integers(1, 30))):
                self.good_step(skip=(source,))
        elif event == "gap_all":  # every channel silent: the watchdog's catch-up
            self.step += int(rng.choice([rng.integers(2, 100), 180_000]))
        elif event == "reorder":  # a step's messages shuffled, the previous pose again after them
            self.good_step(order=list(rng.permutation(INPUTS)))
            self.send_good("pose", (self.step - 2) * PERIOD)
        elif event == "step_in_nanoseconds":  # a driver's bug on a whole step: two agreeing bad stamps
            for name in ("nominal", "pose"):
                self.send(name, self.good_message(name, stamp * 1000).encode())
        return source

    def run(self, cases: int) -> None:
        for _ in range(cases):
            for _ in range(int(self.rng.integers(1, 5))):
                self.good_step()
            source = self.hostile()
            if self.rng.random() < 0.5:  # in place of the input's good message: the step sees it
                self.good_step(skip=(source,))
        for _ in range(10):  # the end: a good stream, clean after a scan and a period
            self.good_step()
        assert self.dirty == dict.fromkeys(INPUTS, False)


def fuzz(value_function: ValueFunction, seed: int, cases: int) -> Harness:
    harness = Harness(value_function, np.random.default_rng(seed))
    harness.run(cases)
    return harness


def test_the_node_survives_hostile_input(value_function: ValueFunction) -> None:
    harness = fuzz(value_function, seed=0, cases=2000)
    assert harness.messages > 10_000 and harness.worst <= harness.loop._catch_up + 2
    # every fail-safe was exercised
    for flag in (
        status_t.SCAN_REJECTED, status_t.POSE_INVALID, status_t.NOMINAL_INVALID, status_t.NOMINAL_CLIPPED,
        status_t.SCAN_STALE, status_t.POSE_STALE, status_t.NOMINAL_STALE, status_t.FAULTY_RAYS,
    ):  # fmt: skip
        assert any(f & flag for f in harness.faults_seen), f"flag {flag} never raised"
    assert harness.loop.refused_stamps > 100


def test_the_fuzz_is_deterministic(value_function: ValueFunction) -> None:
    first, second = fuzz(value_function, 7, 100), fuzz(value_function, 7, 100)
    assert (first.messages, first.loop.steps, first.loop.refused_stamps, first.faults_seen) == (
        second.messages, second.loop.steps, second.loop.refused_stamps, second.faults_seen,
    )  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10))
def test_the_node_survives_ten_times_the_hostile_input(value_function: ValueFunction, seed: int) -> None:
    fuzz(value_function, seed=100 + seed, cases=2000)
