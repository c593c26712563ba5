"""The simulated filters' tuned constants as one typed value, read from ``conf/filter/default.yaml``.

Each default is the value the benchmark's tables were made with; the config file says where each
came from. ``FilterSettings.from_config`` checks every key, so a typo fails before an episode runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from omegaconf import OmegaConf

from ocr_vn.runtime import Objective, StallDetector, TieBreak
from ocr_vn.runtime.filter import DEFAULT_WEIGHTS
from ocr_vn.runtime.qp import check_weights

# the ``filter`` node's keys that are read elsewhere (the objective's name, the speed limit, and
# an episode's filter name and level)
OTHER_KEYS = ("objective", "speed_limit", "name", "delta")


@dataclass(frozen=True)
class FilterSettings:
    """How the simulated filters are tuned (``filter.*`` in the configs).

    Attributes:
        weights: (k_v (m/s)^-2, k_w (rad/s)^-2) of the ``weighted`` and ``turn`` objectives.
        slack_weight: lambda of eq. 16 (the paper's 1e3).
        tie_break: the ``turn`` objective's (``ocr_vn.runtime.TieBreak``).
        stall: when a record says ``blocked`` (``ocr_vn.runtime.StallDetector``, in seconds).
        lead: s, how far ahead every filter reads its value or barrier, for every policy; None:
            each robot profile's lead (``ocr_vn.runtime.profiles``).
        oracle_margin: m, the level the oracles compare the exact value with.
        oracle_lattice: points per axis of the lattice the oracle rounds its bound up to.
        cbf_alpha: 1/s, the CBF's class-K gain; cbf_margin: m added to the robot radius.
        cbf_lead: whether the CBF reads its barrier at the pose the lead predicts, as OCR and the
            oracles read their value (False: at the scan's origin).
        obstacle_speed: m/s, the bound on the obstacles' speed that ``ocr_speed_bound`` adds to
            dbar_xy (``ocr_vn.runtime.obstacle_motion.ConfiguredSpeed``).
        obstacle_window: s, how long ``ocr_speed_scan``'s estimate holds its largest scan's
            speed (``ocr_vn.runtime.obstacle_motion.ScanMotionEstimator``).
        front_cone: rad, the full width of the front cone whose LiDAR readings ``ocr_cone`` and
            ``ocr_cone_no_cal`` keep (the others read as max range; paper VII-B5's pi/2).
        abs_threshold: m, the reach-avoid value under which ``abs`` recovers; abs_steps: the most
            gradient steps of its search; abs_step_size: each step's length in action units
            (``sim.abs_baseline.runtime.ReachAvoidFilter``).
    """

    weights: tuple[float, float] = DEFAULT_WEIGHTS
    slack_weight: float = 1e3
    tie_break: TieBreak = field(default_factory=TieBreak)
    stall: StallDetector = field(default_factory=StallDetector)
    lead: float | None = None
    oracle_margin: float = 0.1
    oracle_lattice: int = 3
    cbf_alpha: float = 1.0
    cbf_margin: float = 0.1
    cbf_lead: bool = True
    obstacle_speed: float = 0.8
    obstacle_window: float = 0.5
    front_cone: float = math.pi / 2
    abs_threshold: float = 0.1
    abs_steps: int = 10
    abs_step_size: float = 0.2

    def __post_init__(self) -> None:
        object.__setattr__(self, "weights", check_weights(tuple(self.weights)))
        if not self.slack_weight > 0:
            raise ValueError(f"filter.slack_weight must be positive, got {self.slack_weight}")
        if self.lead is not None and not (math.isfinite(self.lead) and self.lead >= 0):
            raise ValueError(f"filter.lead must be a time >= 0 in s or null, got {self.lead}")
        if not self.oracle_margin >= 0:
            raise ValueError(f"filter.oracle.margin must be >= 0 (m), got {self.oracle_margin}")
        if (
            isinstance(self.oracle_lattice, bool)
            or not isinstance(self.oracle_lattice, int)
            or self.oracle_lattice < 2
        ):
            raise ValueError(f"filter.oracle.lattice must be an integer >= 2, got {self.oracle_lattice!r}")
        if not (self.cbf_alpha > 0 and self.cbf_margin >= 0):
            raise ValueError(
                f"filter.cbf needs alpha > 0 (1/s) and margin >= 0 (m), got {self.cbf_alpha} "
                f"and {self.cbf_margin}"
            )
        if not isinstance(self.cbf_lead, bool):
            raise ValueError(f"filter.cbf.lead must be true or false, got {self.cbf_lead!r}")
        if not (
            math.isfinite(self.obstacle_speed) and self.obstacle_speed >= 0 and self.obstacle_window >= 0
        ):
            raise ValueError(
                f"filter.obstacle_motion needs speed >= 0 (m/s) and window >= 0 (s), got "
                f"{self.obstacle_speed} and {self.obstacle_window}"
            )

        if not 0 < self.front_cone <= 2 * math.pi:
            raise ValueError(f"filter.front_cone must be a width in (0, 2 pi] rad, got {self.front_cone}")
        if not (
            math.isfinite(self.abs_threshold)
            and isinstance(self.abs_steps, int)
            and not isinstance(self.abs_steps, bool)
            and self.abs_steps >= 1
            and self.abs_step_size > 0
        ):
            raise ValueError(
                f"filter.abs needs a finite threshold (m), steps >= 1 (an integer) and step_size > 0, got "
                f"{self.abs_threshold}, {self.abs_steps!r} and {self.abs_step_size}"
            )

    def objective(self, name: str) -> Objective:
        """The QP objective called ``name`` (``ocr_vn.runtime.OBJECTIVES``), these weights and tie-break."""
        return Objective.named(name, self.weights, self.tie_break)

    def stored(self, motion: bool = False, cone: bool = False, reach_avoid: bool = False) -> dict[str, Any]:
        """JSON-ready, for a benchmark folder's settings; the obstacle-motion settings only with
        ``motion``, the front cone only with ``cone``, ABS's only with ``reach_avoid`` (a folder whose
        filters read them: folders of the other filters predate them)."""
        values = asdict(self)
        values["weights"] = list(self.weights)
        if not motion:
            del values["obstacle_speed"], values["obstacle_window"]
        if not cone:
            del values["front_cone"]
        if not reach_avoid:
            del values["abs_threshold"], values["abs_steps"], values["abs_step_size"]
        return values

    @classmethod
    def from_config(cls, node: Mapping[str, Any]) -> FilterSettings:
        """The settings of a config's ``filter`` node; a ValueError names an unknown key."""
        values = dict(OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node)
        groups = {
            "tie_break": TieBreak,
            "stall": StallDetector,
            "oracle": None,
            "cbf": None,
            "obstacle_motion": None,
            "abs": None,
        }
        known = {"weights", "slack_weight", "lead", "front_cone", *groups, *OTHER_KEYS}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"filter: unknown keys {unknown}; expected some of {sorted(known)}")
        parts = {key: dict(values.get(key) or {}) for key in groups}
        for key, allowed in (
            ("oracle", {"margin", "lattice"}),
            ("cbf", {"alpha", "margin", "lead"}),
            ("obstacle_motion", {"speed", "window"}),
            ("abs", {"threshold", "steps", "step_size"}),
        ):
            extra = sorted(set(parts[key]) - allowed)
            if extra:
                raise ValueError(f"filter.{key}: unknown keys {extra}; expected {sorted(allowed)}")
        try:
            tie_break, stall = TieBreak(**parts["tie_break"]), StallDetector(**parts["stall"])
        except TypeError as err:
            raise ValueError(f"filter.tie_break or filter.stall: {err}") from err
        defaults = cls()
        oracle, cbf, motion, reach = parts["oracle"], parts["cbf"], parts["obstacle_motion"], parts["abs"]
        return cls(
            weights=tuple(values.get("weights", defaults.weights)),
            slack_weight=float(values.get("slack_weight", defaults.slack_weight)),
            tie_break=tie_break,
            stall=stall,
            lead=None if values.get("lead") is None else float(values["lead"]),
            oracle_margin=float(oracle.get("margin", defaults.oracle_margin)),
            oracle_lattice=oracle.get("lattice", defaults.oracle_lattice),
            cbf_alpha=float(cbf.get("alpha", defaults.cbf_alpha)),
            cbf_margin=float(cbf.get("margin", defaults.cbf_margin)),
            cbf_lead=cbf.get("lead", defaults.cbf_lead),
            obstacle_speed=float(motion.get("speed", defaults.obstacle_speed)),
            obstacle_window=float(motion.get("window", defaults.obstacle_window)),
            front_cone=float(values.get("front_cone", defaults.front_cone)),
            abs_threshold=float(reach.get("threshold", defaults.abs_threshold)),
            abs_steps=reach.get("steps", defaults.abs_steps),
            abs_step_size=float(reach.get("step_size", defaults.abs_step_size)),
        )
