"""The OCR value network: a SIREN over (x_r, dbar, scan) with its exact input gradient (docs/training.md).

Inputs are in physical units: x_r = (px m, py m, theta rad) in the frame of the scan's origin,
dbar = (dbar_xy m/s, dbar_theta rad/s), and the scan (num_rays ranges in m). The affine
normalisation of every input and of the output lives in the module as buffers, so training,
calibration, export and the filter all feed physical units and read V in metres.

With ``clearance_prior`` the network does not have to learn the geometry it can read: V is the
clearance that the scan shows at x_r minus a learned non-negative deficit,

    V_psi = l_scan(x_r) - value_scale * softplus(SIREN(x_r, dbar, scan)),
    l_scan(x_r) = min over the scan's polyline of ||p - p_r|| - robot_radius,

where the polyline joins consecutive hit points (a gap wider than ``segment_gap`` splits it). The
true value obeys V <= l (the tube only removes states; docs/data.md), so this form puts the
prior on the safe side: the deficit is what the disturbance costs, zero for dbar_xy = 0.

With ``deficit_horizon`` = T > 0 the deficit's scale grows with the disturbance,
value_scale + T dbar_xy in place of value_scale: a robot standing still is pushed at most dbar_xy T
within the horizon T (docs/data.md), so the deficit lies in about [0, T dbar_xy] and the SIREN
learns its fraction of that bound, one range for every disturbance.

``value_and_grad`` returns V and dV/dx_r by the chain rule written out through the sine layers
(reverse accumulation: one cotangent per layer, the layers' cosines reused from the forward
pass). It is plain tensor algebra, so it exports to ONNX and trains with ordinary backprop;
``value_and_grad_autograd`` gives the same through ``torch.autograd.grad`` for checks.

Under ``torch.autocast`` (bf16 training, ``model.precision=bf16``) only the hidden layers and
their share of the chain rule run in the low precision: the first layer's sin(omega_0 x) of
arguments up to about 30 rad, its map of the cotangent onto x_r, the clearance and the outputs stay
in the parameters' dtype (float32), so V and dV/dx_r come back in it whatever the context.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

STATE_DIM, DISTURBANCE_DIM = 3, 2
# config keys added after checkpoints were first written, with the value those checkpoints ran with
ADDED_CONFIG_DEFAULTS = {"deficit_horizon": 0.0}


class SineLayer(nn.Module):
    """sin(omega_0 * (W x + b)) with the SIREN initialisation (Sitzmann et al., 2020).

    The first layer's weights are uniform in +-1/fan_in; later layers' in +-sqrt(6/fan_in)/omega_0,
    which keeps the pre-activations' distribution the same through depth.
    """

    def __init__(self, fan_in: int, fan_out: int, omega_0: float, first: bool):
        super().__init__()
        self.omega_0 = omega_0
        self.linear = nn.Linear(fan_in, fan_out)
        bound = 1 / fan_in if first else math.sqrt(6 / fan_in) / omega_0
        with torch.no_grad():
            self.linear.weight.uniform_(-bound, bound)

    def preactivation(self, x: torch.Tensor) -> torch.Tensor:
        """omega_0 * (W x + b), (B, fan_out)."""
        return self.omega_0 * self.linear(x)


class OCRValueNetwork(nn.Module):
    """V_psi(x_r, dbar, scan) in metres.

    Args:
        width: units per hidden layer (paper 512).
        depth: hidden sine layers (paper 4).
        omega_0: SIREN frequency (paper 30).
        num_rays: scan length.
        state_scale: half-ranges (m, m, rad) of x_r used to normalise it to about [-1, 1].
        disturbance_bound_lo, disturbance_bound_hi: (dbar_xy, dbar_theta) range seen in training.
        lidar_range: (min, max) of a reading in m.
        value_scale: V = value_scale * (network output) + value_offset, in m (with the clearance
            prior: the deficit's scale).
        value_offset: m (unused with the clearance prior).
        clearance_prior: V = the scan's clearance minus a learned non-negative deficit (the default,
            as conf/model/siren.yaml); False is the paper's plain SIREN.
        robot_radius: m, subtracted from the scan's distance (clearance prior).
        mounting_offset: (x, y) of the sensor in the scan origin's frame, m (clearance prior).
        segment_gap: m, consecutive hits farther apart than this are not joined (clearance prior).
        deficit_horizon: s, the deficit's scale is value_scale + deficit_horizon * dbar_xy
            (clearance prior; 0: value_scale alone).
    """

    def __init__(
        self,
        width: int = 512,
        depth: int = 4,
        omega_0: float = 30.0,
        num_rays: int = 100,
        state_scale: Sequence[float] = (1.0, 1.0, math.pi),
        disturbance_bound_lo: Sequence[float] = (0.0, 0.0),
        disturbance_bound_hi: Sequence[float] = (1.0, 2.0),
        lidar_range: Sequence[float] = (0.2, 10.0),
        value_scale: float = 1.0,
        value_offset: float = 0.0,
        clearance_prior: bool = True,
        robot_radius: float = 0.3,
        mounting_offset: Sequence[float] = (0.0, 0.0),
        segment_gap: float = 0.5,
        deficit_horizon: float = 0.0,
    ):
        super().__init__()
        if width < 1 or depth < 1:
            raise ValueError(f"model width and depth must be positive, got width={width}, depth={depth}")
        lo, hi = torch.tensor(disturbance_bound_lo, dtype=torch.float32), torch.tensor(disturbance_bound_hi)
        lidar_lo, lidar_hi = float(lidar_range[0]), float(lidar_range[1])
        if not (torch.all(hi >= lo) and lidar_hi > lidar_lo and min(state_scale) > 0 and value_scale > 0):
            raise ValueError(
                f"bad normalisation: disturbance_bound [{lo.tolist()}, {hi.tolist()}], lidar_range "
                f"{list(lidar_range)}, state_scale {list(state_scale)}, value_scale {value_scale}"
            )
        if deficit_horizon < 0:
            raise ValueError(f"deficit_horizon must be >= 0 s, got {deficit_horizon}")
        self.config: dict[str, Any] = {
            "width": int(width),
            "depth": int(depth),
            "omega_0": float(omega_0),
            "num_rays": int(num_rays),
            "state_scale": [float(v) for v in state_scale],
            "disturbance_bound_lo": lo.tolist(),
            "disturbance_bound_hi": hi.tolist(),
            "lidar_range": [lidar_lo, lidar_hi],
            "value_scale": float(value_scale),
            "value_offset": float(value_offset),
            "clearance_prior": bool(clearance_prior),
            "robot_radius": float(robot_radius),
            "mounting_offset": [float(v) for v in mounting_offset],
            "segment_gap": float(segment_gap),
            "deficit_horizon": float(deficit_horizon),
        }
        center = torch.cat(
            [torch.zeros(STATE_DIM), (lo + hi) / 2, torch.full((num_rays,), (lidar_lo + lidar_hi) / 2)]
        )
        # a disturbance range of zero width (a fixed bound) still needs a finite scale
        half = torch.cat(
            [
                torch.tensor(state_scale, dtype=torch.float32),
                torch.clamp((hi - lo) / 2, min=1e-3),
                torch.full((num_rays,), (lidar_hi - lidar_lo) / 2),
            ]
        )
        self.register_buffer("input_center", center.float())
        self.register_buffer("input_scale", half.float())
        self.register_buffer("value_scale", torch.tensor(float(value_scale)))
        self.register_buffer("value_offset", torch.tensor(float(value_offset)))
        bearings = torch.linspace(-math.pi, math.pi, num_rays + 1)[:-1]
        self.register_buffer("ray_directions", torch.stack([torch.cos(bearings), torch.sin(bearings)], -1))
        self.register_buffer("sensor_offset", torch.tensor([float(v) for v in mounting_offset]))
        in_features = STATE_DIM + DISTURBANCE_DIM + num_rays
        self.layers = nn.ModuleList(
            SineLayer(in_features if i == 0 else width, width, omega_0, first=i == 0) for i in range(depth)
        )
        self.head = nn.Linear(width, 1)
        with torch.no_grad():
            bound = math.sqrt(6 / width) / omega_0
            self.head.weight.uniform_(-bound, bound)

    @property
    def num_rays(self) -> int:
        return self.config["num_rays"]

    def _inputs(
        self, state: torch.Tensor, disturbance_bound: torch.Tensor, lidar: torch.Tensor
    ) -> torch.Tensor:
        if state.shape[-1] != STATE_DIM or disturbance_bound.shape[-1] != DISTURBANCE_DIM:
            raise ValueError(
                f"expected state (B, 3) and disturbance_bound (B, 2), got {tuple(state.shape)} and "
                f"{tuple(disturbance_bound.shape)}"
            )
        if lidar.shape[-1] != self.num_rays:
            raise ValueError(f"expected lidar (B, {self.num_rays}), got {tuple(lidar.shape)}")
        x = torch.cat([state, disturbance_bound, lidar], dim=-1)
        return (x - self.input_center) / self.input_scale

    def clearance(self, state: torch.Tensor, lidar: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """l_scan (B,) in m at x_r and its gradient (B, 3) (zero in theta_r), by the envelope theorem.

        The distance to the nearest point q of the scan's polyline has gradient (p_r - q) / |p_r - q|;
        a scan without hits reads max_range.
        """
        max_range = self.config["lidar_range"][1]
        hit = lidar < max_range - 1e-4  # (B, R)
        points = self.sensor_offset + lidar.unsqueeze(-1) * self.ray_directions  # (B, R, 2)
        following = torch.roll(points, -1, dims=1)
        joined = hit & torch.roll(hit, -1, dims=1)
        joined = joined & ((following - points).norm(dim=-1) < self.config["segment_gap"])
        end = torch.where(joined.unsqueeze(-1), following, points)
        edge = end - points
        relative = state[:, None, :2] - points
        t = ((relative * edge).sum(-1) / (edge * edge).sum(-1).clamp(min=1e-12)).clamp(0.0, 1.0)
        nearest = points + t.unsqueeze(-1) * edge
        gap = state[:, None, :2] - nearest
        distance = torch.where(hit, gap.norm(dim=-1), torch.full_like(t, max_range))
        closest, index = distance.min(dim=-1)
        direction = torch.gather(gap, 1, index[:, None, None].expand(-1, 1, 2)).squeeze(1)
        direction = direction / closest.clamp(min=1e-6).unsqueeze(-1)
        direction = torch.where((closest < max_range).unsqueeze(-1), direction, torch.zeros_like(direction))
        grad = torch.cat([direction, torch.zeros_like(direction[:, :1])], dim=-1)
        return closest - self.config["robot_radius"], grad

    def deficit_scale(self, disturbance_bound: torch.Tensor) -> torch.Tensor:
        """The deficit's scale in m: value_scale + deficit_horizon * dbar_xy, (B,) (a scalar for 0 s)."""
        if not self.config["deficit_horizon"]:
            return self.value_scale
        dbar_xy = disturbance_bound[:, 0].clamp(min=0.0).to(self.value_scale.dtype)
        return self.value_scale + self.config["deficit_horizon"] * dbar_xy

    def _first_preactivation(self, x: torch.Tensor) -> torch.Tensor:
        """The first layer's omega_0 (W x + b) in the parameters' dtype, even under autocast."""
        with torch.autocast(x.device.type, enabled=False):
            return self.layers[0].preactivation(x.to(self.head.weight.dtype))

    def _siren(self, h: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The head's output (B,) and each layer's cosines, from normalised inputs."""
        z = self._first_preactivation(h)
        h, cosines = torch.sin(z), [torch.cos(z)]
        for layer in self.layers[1:]:
            z = layer.preactivation(h)
            h = torch.sin(z)
            cosines.append(torch.cos(z))
        return self.head(h).squeeze(-1).to(self.head.weight.dtype), cosines

    def forward(
        self, state: torch.Tensor, disturbance_bound: torch.Tensor, lidar: torch.Tensor
    ) -> torch.Tensor:
        """V (B,) in m for state (B, 3), disturbance_bound (B, 2), lidar (B, num_rays)."""
        h = torch.sin(self._first_preactivation(self._inputs(state, disturbance_bound, lidar)))
        for layer in self.layers[1:]:
            h = torch.sin(layer.preactivation(h))
        out = self.head(h).squeeze(-1).to(self.head.weight.dtype)
        if self.config["clearance_prior"]:
            deficit = self.deficit_scale(disturbance_bound) * nn.functional.softplus(out)
            return self.clearance(state, lidar)[0] - deficit
        return out * self.value_scale + self.value_offset

    def value_and_grad(
        self, state: torch.Tensor, disturbance_bound: torch.Tensor, lidar: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """V (B,) in m and dV/dx_r (B, 3), by the explicit chain rule.

        With h_l = sin(z_l), z_l = omega_0 (W_l h_{l-1} + b_l), the cotangent runs back as
        g_{l-1} = omega_0 W_l^T (cos(z_l) * g_l), starting from the head's weights; the first
        layer maps it onto the normalised inputs, and the state's scale maps it onto x_r. With the
        clearance prior the deficit's softplus contributes its sigmoid and the clearance its own
        gradient.
        """
        out, cosines = self._siren(self._inputs(state, disturbance_bound, lidar))
        g = self.head.weight.expand(out.shape[0], -1)  # d out / dh_L, (B, width)
        for layer, cosine in zip(reversed(self.layers[1:]), reversed(cosines[1:]), strict=True):
            g = (g * cosine) @ (layer.omega_0 * layer.linear.weight)
        first = self.layers[0]
        with torch.autocast(g.device.type, enabled=False):
            g = (g.to(cosines[0].dtype) * cosines[0]) @ (first.omega_0 * first.linear.weight[:, :STATE_DIM])
        g = g * (self.value_scale / self.input_scale[:STATE_DIM])
        if self.config["clearance_prior"]:
            clearance, clearance_grad = self.clearance(state, lidar)
            scale = self.deficit_scale(disturbance_bound)
            value = clearance - scale * nn.functional.softplus(out)
            slope = torch.sigmoid(out) * (scale / self.value_scale)  # d deficit / d out over value_scale
            return value, clearance_grad - slope.unsqueeze(-1) * g
        return out * self.value_scale + self.value_offset, g

    def value_and_grad_autograd(
        self,
        state: torch.Tensor,
        disturbance_bound: torch.Tensor,
        lidar: torch.Tensor,
        create_graph: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """V and dV/dx_r through ``torch.autograd.grad`` (double backward when trained on)."""
        with torch.enable_grad():
            state = state.detach().requires_grad_(True)
            value = self(state, disturbance_bound, lidar)
            (grad,) = torch.autograd.grad(value.sum(), state, create_graph=create_graph)
        return value, grad


def network_kwargs(spec: Any) -> dict[str, Any]:
    """The normalisation and geometry arguments of ``OCRValueNetwork`` for an
    ``ocr_vn.spec.DeploymentSpec``."""
    return {
        "num_rays": spec.lidar.num_rays,
        "state_scale": (spec.query_radius, spec.query_radius, math.pi),
        "disturbance_bound_lo": tuple(spec.disturbance_lo),
        "disturbance_bound_hi": tuple(spec.disturbance_hi),
        "lidar_range": (spec.lidar.min_range, spec.lidar.max_range),
        "robot_radius": spec.robot_radius,
        "mounting_offset": tuple(spec.lidar.mounting_offset),
    }
