"""The SIREN value network: its explicit gradient, normalisation and initialisation (docs/training.md)."""

from __future__ import annotations

import math

import pytest
import torch

from ocr_vn.siren import OCRValueNetwork


def inputs(batch: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    state = torch.cat(
        [torch.rand(batch, 2, generator=g) * 2 - 1, (torch.rand(batch, 1, generator=g) * 2 - 1) * math.pi], 1
    )
    dbar = torch.rand(batch, 2, generator=g) * torch.tensor([1.0, 2.0])
    lidar = 0.2 + 9.8 * torch.rand(batch, 100, generator=g)
    return state, dbar, lidar


@pytest.mark.parametrize(("width", "depth", "value_scale"), [(32, 1, 1.0), (64, 3, 2.5), (128, 4, 0.5)])
def test_explicit_gradient_equals_autograd(width: int, depth: int, value_scale: float) -> None:
    torch.manual_seed(width)
    net = OCRValueNetwork(
        width=width,
        depth=depth,
        value_scale=value_scale,
        state_scale=(0.8, 1.2, math.pi),
        clearance_prior=False,
    ).double()
    state, dbar, lidar = (x.double() for x in inputs(64))
    value, grad = net.value_and_grad(state, dbar, lidar)
    reference_value, reference_grad = net.value_and_grad_autograd(state, dbar, lidar)
    torch.testing.assert_close(value, reference_value, rtol=0, atol=1e-12)
    torch.testing.assert_close(grad, reference_grad, rtol=1e-9, atol=1e-12)
    assert grad.abs().max() > 1e-4  # a real gradient, not zeros


def test_explicit_gradient_trains_like_double_backward() -> None:
    torch.manual_seed(0)
    net = OCRValueNetwork(width=48, depth=3, clearance_prior=False).double()
    state, dbar, lidar = (x.double() for x in inputs(32, seed=1))
    target = torch.randn(32, 3, dtype=torch.float64)

    def parameter_grads(method: str) -> list[torch.Tensor]:
        net.zero_grad()
        _, grad = (
            net.value_and_grad(state, dbar, lidar)
            if method == "explicit"
            else net.value_and_grad_autograd(state, dbar, lidar)
        )
        (grad - target).pow(2).sum().backward()
        return [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in net.parameters()]

    for a, b in zip(parameter_grads("explicit"), parameter_grads("autograd"), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-8, atol=1e-12)


def test_inputs_are_physical_units_and_the_normalisation_is_in_the_state_dict() -> None:
    net = OCRValueNetwork(
        width=16,
        depth=2,
        disturbance_bound_lo=(0.0, 0.0),
        disturbance_bound_hi=(1.0, 2.0),
        clearance_prior=False,
    )
    keys = set(net.state_dict())
    assert {"input_center", "input_scale", "value_scale", "value_offset"} <= keys
    # a scan at mid-range, a mid-range disturbance and a zero state normalise to zeros
    x = net._inputs(torch.zeros(1, 3), torch.tensor([[0.5, 1.0]]), torch.full((1, 100), 5.1))
    torch.testing.assert_close(x, torch.zeros(1, 105))
    doubled = OCRValueNetwork(width=16, depth=2, value_scale=2.0, value_offset=0.5, clearance_prior=False)
    doubled.load_state_dict(
        {**net.state_dict(), "value_scale": torch.tensor(2.0), "value_offset": torch.tensor(0.5)}
    )
    state, dbar, lidar = inputs(8)
    torch.testing.assert_close(doubled(state, dbar, lidar), 2 * net(state, dbar, lidar) + 0.5)


def test_siren_initialisation_bounds() -> None:
    net = OCRValueNetwork(width=256, depth=3, omega_0=30.0, clearance_prior=False)
    assert net.layers[0].linear.weight.abs().max() <= 1 / 105
    assert net.layers[0].linear.weight.abs().max() > 0.9 / 105
    bound = math.sqrt(6 / 256) / 30
    assert net.layers[1].linear.weight.abs().max() <= bound
    assert net.layers[1].linear.weight.abs().max() > 0.9 * bound


def test_bad_shapes_are_refused() -> None:
    net = OCRValueNetwork(width=16, depth=1)
    state, dbar, lidar = inputs(4)
    with pytest.raises(ValueError, match=r"lidar \(B, 100\)"):
        net(state, dbar, lidar[:, :50])
    with pytest.raises(ValueError, match="state"):
        net(state[:, :2], dbar, lidar)
    with pytest.raises(ValueError, match="width"):
        OCRValueNetwork(width=0)


def test_clearance_prior_gradient_equals_autograd_and_the_value_never_exceeds_the_clearance() -> None:
    torch.manual_seed(3)
    net = OCRValueNetwork(width=32, depth=2, clearance_prior=True, mounting_offset=(0.1, 0.0)).double()
    state, dbar, lidar = (x.double() for x in inputs(64, seed=2))
    lidar[:, 40:60] = 10.0  # a stretch of misses splits the polyline
    value, grad = net.value_and_grad(state, dbar, lidar)
    reference_value, reference_grad = net.value_and_grad_autograd(state, dbar, lidar)
    torch.testing.assert_close(value, reference_value, rtol=0, atol=1e-12)
    torch.testing.assert_close(grad, reference_grad, rtol=1e-9, atol=1e-12)
    clearance, _ = net.clearance(state, lidar)
    assert torch.all(value <= clearance)


def test_a_deficit_horizon_scales_the_deficit_by_the_disturbance_and_keeps_the_exact_gradient() -> None:
    """deficit_horizon T: the same weights' deficit times (value_scale + T dbar_xy) / value_scale."""
    torch.manual_seed(5)
    plain = OCRValueNetwork(width=32, depth=2, value_scale=0.2, mounting_offset=(0.1, 0.0)).double()
    scaled = OCRValueNetwork(
        width=32, depth=2, value_scale=0.2, mounting_offset=(0.1, 0.0), deficit_horizon=2.0
    )
    scaled = scaled.double()
    scaled.load_state_dict(plain.state_dict())
    state, dbar, lidar = (x.double() for x in inputs(64, seed=6))
    dbar[:8, 0] = 0.0  # no translational disturbance: the scale is value_scale alone
    clearance, _ = plain.clearance(state, lidar)
    ratio = (clearance - scaled(state, dbar, lidar)) / (clearance - plain(state, dbar, lidar))
    value_scale = plain.value_scale  # 0.2 as float32 holds it, in float64
    torch.testing.assert_close(ratio, (value_scale + 2.0 * dbar[:, 0]) / value_scale, rtol=1e-9, atol=0)
    value, grad = scaled.value_and_grad(state, dbar, lidar)
    reference_value, reference_grad = scaled.value_and_grad_autograd(state, dbar, lidar)
    torch.testing.assert_close(value, reference_value, rtol=0, atol=1e-12)
    torch.testing.assert_close(grad, reference_grad, rtol=1e-9, atol=1e-12)
    assert torch.all(value <= clearance)
    with pytest.raises(ValueError, match="deficit_horizon must be >= 0 s, got -1"):
        OCRValueNetwork(width=8, depth=1, deficit_horizon=-1.0)


def test_without_a_deficit_horizon_value_and_gradient_are_the_fixed_scales() -> None:
    """deficit_horizon 0 (every model trained before it existed) computes V = l - value_scale
    softplus(out) and its gradient as before, to float32 round-off (1e-6 relative; a scale that
    followed the disturbance bound or a missing factor moves them by far more), so those models
    keep their values."""
    torch.manual_seed(7)
    net = OCRValueNetwork(width=32, depth=2, value_scale=0.7)
    state, dbar, lidar = inputs(64, seed=8)
    out, cosines = net._siren(net._inputs(state, dbar, lidar))
    g = net.head.weight.expand(64, -1)
    for layer, cosine in zip(reversed(net.layers[1:]), reversed(cosines[1:]), strict=True):
        g = (g * cosine) @ (layer.omega_0 * layer.linear.weight)
    g = (g * cosines[0]) @ (net.layers[0].omega_0 * net.layers[0].linear.weight[:, :3])
    g = g * (net.value_scale / net.input_scale[:3])
    clearance, clearance_grad = net.clearance(state, lidar)
    value, grad = net.value_and_grad(state, dbar, lidar)
    expected_value = clearance - net.value_scale * torch.nn.functional.softplus(out)
    expected_grad = clearance_grad - torch.sigmoid(out).unsqueeze(-1) * g
    torch.testing.assert_close(value, expected_value, rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(grad, expected_grad, rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(net(state, dbar, lidar), value, rtol=1e-6, atol=1e-7)


def test_clearance_of_a_wall_scan_is_the_distance_to_the_wall() -> None:
    """A straight wall at x = 2 m seen by every forward ray: l = 2 - px - robot_radius."""
    net = OCRValueNetwork(width=8, depth=1, clearance_prior=True, robot_radius=0.3, segment_gap=0.5).double()
    bearings = torch.linspace(-math.pi, math.pi, 101, dtype=torch.float64)[:-1]
    forward = torch.cos(bearings) > 0.3
    ranges = torch.where(forward, 2.0 / torch.cos(bearings).clamp(min=1e-3), torch.tensor(10.0)).clamp(
        max=10.0
    )
    state = torch.tensor([[0.0, 0.0, 0.0], [0.5, 0.2, 1.0], [-0.4, -0.3, -2.0]], dtype=torch.float64)
    clearance, grad = net.clearance(state, ranges.expand(3, -1))
    torch.testing.assert_close(clearance, 2.0 - state[:, 0] - 0.3, rtol=0, atol=1e-6)
    torch.testing.assert_close(
        grad, torch.tensor([[-1.0, 0.0, 0.0]] * 3, dtype=torch.float64), rtol=0, atol=1e-6
    )


def test_the_networks_default_is_the_projects_clearance_prior() -> None:
    """``OCRValueNetwork()`` is the default model's kind (conf/model/siren.yaml), not the plain SIREN."""
    assert OCRValueNetwork(width=8, depth=1).config["clearance_prior"] is True


def test_under_bf16_autocast_the_first_layer_and_the_outputs_stay_float32() -> None:
    """sin(30 x) of the first layer would lose phase in bf16: only the hidden layers drop to it."""
    torch.manual_seed(0)
    net = OCRValueNetwork(width=64, depth=3)
    state, dbar, lidar = inputs(128)
    dtypes = {}
    for name in ("0", "1", "2"):
        net.layers[int(name)].linear.register_forward_hook(
            lambda module, args, out, name=name: dtypes.__setitem__(name, out.dtype)
        )
    reference_value, reference_grad = net.value_and_grad(state, dbar, lidar)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        value, grad = net.value_and_grad(state, dbar, lidar)
    assert dtypes == {"0": torch.float32, "1": torch.bfloat16, "2": torch.bfloat16}
    assert value.dtype == grad.dtype == torch.float32
    torch.testing.assert_close(value, reference_value, rtol=0, atol=2e-2)
    torch.testing.assert_close(grad, reference_grad, rtol=0, atol=5e-2)
    assert not torch.equal(value, reference_value)
