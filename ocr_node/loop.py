"""The safety node on LCM: subscriptions, the control-rate schedule and the watchdog.

``NodeLoop`` subscribes ``SafetyNode``'s inputs on one LCM object and publishes the safe twist and
the status on another (the same one on a robot; a different one when replaying a log, since LCM's
file provider only reads). A pose makes a step (the state estimator paces the loop), so the safe
twist leaves within the step's compute time of the pose's arrival. Steps are due one control
period apart in the poses' own stamps: a pose stamped up to a quarter period before the due time
makes a step, and the next is due a period later (a faster estimator is decimated to the control
rate; delivery jitter does not matter, the stamps are the estimator's). When no step has run for
1.5 control periods, a watchdog step runs, and then one every period: the node keeps publishing at
the control rate, so each fail-safe engages within a control period of its limit even when every
input has stopped.

Time is microseconds. ``clock`` gives the node's time (the robot's wall clock by default: inputs
must be stamped on the same, synchronised clock); with ``clock=None`` the node's time is the
latest stamp it has received, which makes a replay of a log at any speed behave as the live run
did: watchdog steps then run at their deadlines as the stamps pass them.

Stamps are checked on arrival, before they can move time or displace a held input. A stamp that
is not microseconds (beyond the year 2100: nanoseconds), more than ``Limits.future`` ahead of the
node's time or more than ``PLAUSIBLE_PAST`` behind it is refused on its own, with what was
expected. In message time the future tolerance is at least a control period (time passes by the
stamps), and a stamp off the timeline may also be the first after a silence of every input: the
next message decides. If it agrees with the held one (within the longest input limit), the
two start the new timeline and are delivered in order; if it continues the old one, the held
message was an outlier and is refused. A timeline that goes back drops the inputs held ahead of
it (``SafetyNode.forget``). After a gap the watchdog catches up only until every input limit has
passed (the steps after would be the same stops) and then steps at the present.
"""

from __future__ import annotations

import logging
import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import lcm

from ocr_node.node import STOPS, SafetyNode
from ocr_node.ocr_lcm import pose_t, scan_t, twist_t

log = logging.getLogger(__name__)
EARLY = 0.25  # control periods before its due time that a pose's stamp still makes a step
LATE = 0.5  # control periods after its due time that a pose's stamp keeps the schedule
WATCHDOG = 1.5  # control periods without a step before the node steps on its own
PLAUSIBLE_PAST = 10.0  # s: a stamp further behind is another clock (zero, an epoch), not a late message
MAX_UTIME = 4_102_444_800_000_000  # us, 2100-01-01: a larger stamp is not microseconds since the epoch
MAX_CATCH_UP = 1000  # watchdog steps at most after a gap, whatever the limits


@dataclass(frozen=True)
class Channels:
    """The LCM channel names (the paper's code's by default)."""

    scan: str = "LIDAR_SCAN"
    pose: str = "ROBOT_STATE"
    nominal: str = "NOMINAL_COMMAND"
    safe: str = "SAFE_COMMAND"
    status: str = "SAFETY_STATUS"


class Publisher(Protocol):
    """Where the node's outputs go: an ``lcm.LCM``, or a collector (``ocr_node.replay.Outputs``)."""

    def publish(self, channel: str, data: bytes) -> None: ...


def stamp_problem(source: str, utime: int, now: int | None, ahead: float, behind: float) -> str | None:
    """Why ``utime`` (us) is not a plausible stamp at the node's time ``now`` (us; None: no time
    yet), at most ``ahead`` s ahead of it and ``behind`` s behind it; None when it is."""
    if not -MAX_UTIME <= utime <= MAX_UTIME:
        return (
            f"{source} stamped {utime} us: expected microseconds, at most {MAX_UTIME} (the year 2100)"
            f"{' (nanoseconds?)' if abs(utime) // 1000 <= MAX_UTIME else ''}: refused"
        )
    if now is None:
        return None
    offset = (utime - now) / 1e6
    nanoseconds = -behind <= (utime // 1000 - now) / 1e6 <= ahead and utime != 0
    hint = " (nanoseconds?)" if nanoseconds else " (an unset stamp?)" if utime == 0 else ""
    if offset > ahead:
        return (
            f"{source} stamped {offset:.3f} s ahead of the node's time ({now} us): expected at most "
            f"{ahead:.3f} s ahead{hint}: refused"
        )
    if offset < -behind:
        return (
            f"{source} stamped {-offset:.3f} s behind the node's time ({now} us): expected at most "
            f"{behind:g} s behind{hint}: refused"
        )
    return None


def wall_clock() -> int:
    """Microseconds since the epoch: the usual LCM ``utime``."""
    return time.time_ns() // 1000


class NodeLoop:
    """Runs a ``SafetyNode`` on LCM (see the module docstring).

    Args:
        node: the node's core.
        lc: where the inputs arrive.
        out: where the safe twist and the status go (None: ``lc``).
        channels: the channel names.
        clock: the node's time in microseconds; None: the latest input stamp (replays).
    """

    def __init__(
        self,
        node: SafetyNode,
        lc: lcm.LCM,
        out: Publisher | None = None,
        channels: Channels | None = None,
        clock: Callable[[], int] | None = wall_clock,
    ):
        self.node, self.lc, self.out = node, lc, lc if out is None else out
        self.channels = channels or Channels()
        self.clock = clock
        self.period = round(node.control_period * 1e6)
        self._early, self._late = round(EARLY * self.period), round(LATE * self.period)
        self.steps = 0
        self.refused_stamps = 0  # messages refused for their stamp (see the module docstring)
        limits = node.limits
        longest = max(limits.scan, limits.pose, limits.nominal)
        # in message time a step's stamps pass a period after the last step's: that is no clock fault
        self._ahead = limits.future if clock is not None else max(limits.future, node.control_period)
        self._window = round(max(longest, self._ahead) * 1e6)  # us: two stamps of one new timeline
        self._catch_up = min(MAX_CATCH_UP, math.ceil(longest / node.control_period) + 1)
        self._held: tuple[str, Any, str] | None = None  # message time: a message off the timeline
        self._latest: int | None = None  # the latest input stamp (the time when clock is None)
        self._due: int | None = None  # the pose stamp the next step is due at
        self._watchdog_at: int | None = None  # the node's time of the next watchdog step
        self._reported: dict[str, Any] = {}  # the last problem logged per source
        self._subscriptions = [
            lc.subscribe(self.channels.scan, self._on_scan),
            lc.subscribe(self.channels.pose, self._on_pose),
            lc.subscribe(self.channels.nominal, self._on_nominal),
        ]

    def spin(self, duration: float | None = None) -> None:
        """Handles inputs and runs the watchdog until ``duration`` seconds of the node's clock pass
        (None: forever). Needs a clock."""
        if self.clock is None:
            raise ValueError("spin needs a clock; replay a log with replay()")
        start = self.clock()
        if self._watchdog_at is None:
            self._watchdog_at = start + self.period
        end = None if duration is None else start + round(duration * 1e6)
        while end is None or self.clock() < end:
            wait = self._watchdog_at - self.clock()
            if end is not None:
                wait = min(wait, end - self.clock())
            self.lc.handle_timeout(max(0, wait // 1000))
            self._watchdog(self.clock())

    def replay(self) -> int:
        """Handles every message of a log file provider until its end; returns the steps taken."""
        while True:
            try:
                self.lc.handle()
            except OSError:  # the file provider's end of the log
                if self._held is not None:  # nothing came after it to decide: refused
                    self._refuse(*self._held)
                    self._held = None
                return self.steps

    def close(self) -> None:
        """Stops listening (the LCM objects stay the caller's)."""
        for subscription in self._subscriptions:
            self.lc.unsubscribe(subscription)
        self._subscriptions = []

    def _arrived(self, stamp: int | None) -> int:
        """Advances message time to ``stamp`` (running the watchdog steps it passes); the node's time."""
        if self.clock is not None:
            now = self.clock()
        else:
            if stamp is not None:
                self._latest = stamp if self._latest is None else max(self._latest, stamp)
            now = self._latest if self._latest is not None else 0
        if self._watchdog_at is None:
            self._watchdog_at = now + self.period
        self._watchdog(now)
        return now

    def _watchdog(self, now: int) -> None:
        """Steps for each watchdog time passed (in message time at that time itself, live at
        ``now``), the catch-up after a gap bounded (see the module docstring)."""
        steps = 0
        while self._watchdog_at is not None and now >= self._watchdog_at:
            if steps == self._catch_up:  # every limit has passed: the steps to come are the same stops
                self._watchdog_at += (now - self._watchdog_at) // self.period * self.period
            self._step(self._watchdog_at if self.clock is None else now, self.period)
            steps += 1

    def _step(self, now: int, watchdog_after: int) -> None:
        twist, status = self.node.step(now)
        self.out.publish(self.channels.safe, twist.encode())
        self.out.publish(self.channels.status, status.encode())
        self.steps += 1
        self._watchdog_at = now + watchdog_after
        stops = status.faults & STOPS
        self._report("stop", stops or None, logging.WARNING, status.reason)

    def _on_scan(self, channel: str, data: bytes) -> None:
        self._admit("scan", decode(scan_t, data))

    def _on_nominal(self, channel: str, data: bytes) -> None:
        self._admit("nominal", decode(twist_t, data))

    def _on_pose(self, channel: str, data: bytes) -> None:
        self._admit("pose", decode(pose_t, data))

    def _admit(self, source: str, message: Any) -> None:
        """Delivers ``message`` (None: undecodable, the node's fault) if its stamp is plausible;
        refuses it, or in message time holds it for the next message to decide (module docstring)."""
        if message is None:
            self._deliver(source, None)
            return
        now = self._latest if self.clock is None else self.clock()
        problem = stamp_problem(source, message.utime, now, self._ahead, PLAUSIBLE_PAST)
        held, self._held = self._held, None
        if problem is None:
            if held is not None:  # the stream went on without it: an outlier
                self._refuse(*held)
            self._deliver(source, message)
        elif self.clock is not None or stamp_problem(source, message.utime, None, 0, 0) is not None:
            self._held = held  # not microseconds at all: it decides nothing
            self._refuse(source, message, problem)
        elif held is not None and abs(message.utime - held[1].utime) <= self._window:
            if held[1].utime < now:  # a timeline that goes back: the inputs held ahead of it were false
                self.node.forget(max(held[1].utime, message.utime) + self._window)
                self._latest = self._due = self._watchdog_at = None
            self._deliver(*held[:2])
            self._deliver(source, message)
        else:
            if held is not None:
                self._refuse(*held)
            self._held = (source, message, problem)

    def _refuse(self, source: str, message: Any, problem: str) -> None:
        self.refused_stamps += 1
        self._report(source, problem, logging.WARNING)

    def _deliver(self, source: str, message: Any) -> None:
        """``message`` to the node at its stamp (advancing message time); a pose makes a step when due."""
        now = self._arrived(None if message is None else message.utime)
        if source == "scan":
            self._report("scan", self.node.receive_scan(message), logging.ERROR)
            return
        if source == "nominal":
            self._report("nominal", self.node.receive_nominal(message), logging.WARNING)
            return
        pose = message
        self._report("pose", self.node.receive_pose(pose), logging.WARNING)
        if pose is not None and (self._due is None or pose.utime >= self._due - self._early):
            self._step(now, round(WATCHDOG * self.period))
            # on schedule, the next step is due a period after this one's due time; else a period on
            on_time = self._due is not None and pose.utime < self._due + self._late
            self._due = self._due + self.period if on_time else pose.utime + self.period

    def _report(self, source: str, problem: Any, level: int, message: str | None = None) -> None:
        """Logs ``message`` (default: ``problem``) when the problem of ``source`` starts, changes or ends."""
        previous = self._reported.get(source)
        if problem != previous:
            if problem is not None:
                log.log(level, "%s: %s", source, problem if message is None else message)
            elif previous is not None:
                log.info("%s: recovered", source)
            self._reported[source] = problem


def decode(kind: Any, data: bytes) -> Any:
    """``kind.decode(data)``, or None for bytes that are not a ``kind`` (another type, truncated)."""
    try:
        return kind.decode(data)
    except (ValueError, struct.error):
        return None
