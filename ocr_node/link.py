"""The robot's side of the node's channels, and a filter that puts the node into a MuJoCo episode.

``RobotLink`` publishes what a robot's drivers publish (the scan, the pose estimate, the nominal
twist) and collects what the node returns. ``NodeFilter`` is a ``sim.types.Filter`` (called with
the nominal twist and the step's observation: scan, its age, pose; answering a decision's twist,
active and record) that goes through a node over LCM, stamping each step with the episode's time;
it imports nothing of ``sim``, so the robot side stays free of MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import lcm
import numpy as np

from ocr_node.loop import Channels, NodeLoop
from ocr_node.node import SafetyNode, record_of
from ocr_node.ocr_lcm import pose_t, scan_t, status_t, twist_t
from ocr_node.replay import EventRecorder
from ocr_vn.runtime import FilterRecord, Objective, SpeedLimit, ValueFunction
from ocr_vn.spec import ControlBox, LidarSpec


def scan_message(utime: int, ranges: np.ndarray, lidar: LidarSpec) -> scan_t:
    """A ``scan_t`` of ``ranges`` (num_rays,) m in the layout of ``lidar`` (the contract's)."""
    bearings = lidar.bearings()
    scan = scan_t()
    scan.utime = utime
    scan.angle_min, scan.angle_increment = float(bearings[0]), float(bearings[1] - bearings[0])
    scan.range_min, scan.range_max = lidar.min_range, lidar.max_range
    scan.sensor_offset = list(lidar.mounting_offset)
    scan.ranges = np.asarray(ranges, dtype=np.float64).tolist()
    scan.num_ranges = len(scan.ranges)
    return scan


def pose_message(utime: int, pose: np.ndarray) -> pose_t:
    """A ``pose_t`` of ``pose`` (3,): x m, y m, theta rad."""
    message = pose_t()
    message.utime = utime
    message.x, message.y, message.theta = (float(v) for v in pose)
    return message


def twist_message(utime: int, twist: np.ndarray) -> twist_t:
    """A ``twist_t`` of ``twist`` (2,): v m/s, w rad/s."""
    message = twist_t()
    message.utime = utime
    message.v, message.w = float(twist[0]), float(twist[1])
    return message


class RobotLink:
    """Publishes a robot's inputs to the node on ``lc`` and collects its outputs.

    Args:
        lc: the LCM object the node listens on (memq:// when both live in one process).
        lidar: the layout the scans are sent in.
        channels: the channel names.
    """

    def __init__(self, lc: lcm.LCM, lidar: LidarSpec, channels: Channels | None = None):
        self.lc, self.lidar = lc, lidar
        self.channels = channels or Channels()
        self.twists: dict[int, twist_t] = {}
        self.statuses: dict[int, status_t] = {}
        lc.subscribe(self.channels.safe, lambda _, data: self._keep(self.twists, twist_t.decode(data)))
        lc.subscribe(self.channels.status, lambda _, data: self._keep(self.statuses, status_t.decode(data)))

    @staticmethod
    def _keep(store: dict, message: twist_t | status_t) -> None:
        store[message.utime] = message

    def send_scan(self, utime: int, ranges: np.ndarray) -> None:
        self.lc.publish(self.channels.scan, scan_message(utime, ranges, self.lidar).encode())

    def send_pose(self, utime: int, pose: np.ndarray) -> None:
        self.lc.publish(self.channels.pose, pose_message(utime, pose).encode())

    def send_nominal(self, utime: int, nominal: np.ndarray) -> None:
        self.lc.publish(self.channels.nominal, twist_message(utime, nominal).encode())

    def wait(self, after: int, timeout: float = 1.0) -> tuple[twist_t, status_t]:
        """The node's first twist and status stamped at or after ``after`` (us), handling LCM until
        both came; older ones are dropped.

        Raises:
            TimeoutError: nothing for ``timeout`` seconds (no node listening, or it died).
        """
        while True:
            steps = [utime for utime in self.twists if utime >= after and utime in self.statuses]
            if steps:
                utime = min(steps)
                twist, status = self.twists[utime], self.statuses[utime]
                for store in (self.twists, self.statuses):
                    for old in [u for u in store if u <= utime]:
                        del store[old]
                return twist, status
            if self.lc.handle_timeout(round(timeout * 1000)) <= 0:
                raise TimeoutError(f"no safe twist stamped at or after {after} us within {timeout} s")


@dataclass
class NodeFilter:
    """A ``sim.episode`` filter through a node: sends the pose estimate, each new scan and the
    nominal twist, applies the safe twist. Step i is stamped i * control_period (the scan at its
    capture time, from its age), so the node's time is the episode's.

    Attributes:
        link: the robot's side of the node's channels.
        control_period: s, the episode's.
        delta: the node's level (m), as the episode reports it.
        statuses: the node's status of every step.
        recorder: the event log of the link's LCM object, if one is written (``close`` ends it).
    """

    link: RobotLink
    control_period: float
    delta: float | None
    statuses: list[status_t] = field(default_factory=list)
    recorder: EventRecorder | None = None
    _scan: np.ndarray | None = None

    @property
    def now(self) -> int:
        """The current step's stamp (microseconds)."""
        return round(len(self.statuses) * self.control_period * 1e6)

    def __call__(self, nominal: np.ndarray, observation) -> tuple[np.ndarray, bool, FilterRecord]:
        """The fields of a ``sim.types.Decision``: the node's twist (2,), active, its record."""
        now = self.now
        if observation.scan is not self._scan:  # the episode takes a new scan array at each scan
            self._scan = observation.scan
            self.link.send_scan(now - round(observation.scan_age * 1e6), observation.scan)
        self.link.send_nominal(now, nominal)
        self.link.send_pose(now, observation.pose)
        twist, status = self.link.wait(now)
        self.statuses.append(status)
        return np.array([twist.v, twist.w]), status.active, record_of(status)

    @classmethod
    def decide_many(cls, filters: list[NodeFilter], nominals: list, observations: list) -> list[tuple]:
        """Each filter's call in turn: every node answers one robot."""
        return [f(n, o) for f, n, o in zip(filters, nominals, observations, strict=True)]

    def close(self) -> None:
        """Ends the event log, if one is written."""
        if self.recorder is not None:
            self.recorder.close()


def in_process_filter(
    value_function: ValueFunction,
    control_period: float,
    objective: Objective | str = "paper",
    delta: float | None = None,
    box: ControlBox | None = None,
    link: type[RobotLink] = RobotLink,
    record: Path | str | None = None,
    lead: float = 0.0,
    speed_limit: SpeedLimit | None = None,
) -> NodeFilter:
    """A ``NodeFilter`` whose node (the ``ocr`` mode of the runtime filter) runs in this process on
    memq://, in message time (the episode's); ``record`` writes every message to an event log;
    ``lead`` (s) and ``speed_limit`` are the filter's (``SafetyNode.from_model``)."""
    lc = lcm.LCM("memq://")
    node = SafetyNode.from_model(
        value_function, control_period, "ocr", objective, delta, box, lead=lead, speed_limit=speed_limit
    )
    NodeLoop(node, lc, clock=None)
    node_filter = NodeFilter(link(lc, value_function.spec.lidar), control_period, node.filter.delta)
    if record is not None:
        node_filter.recorder = EventRecorder(lc, record, lambda: node_filter.now)
    return node_filter
