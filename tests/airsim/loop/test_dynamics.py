"""Taxi dynamics: the exact integrator against the circular-arc closed form and fine RK4, signs, failure set."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from airsim.loop import dynamics

RNG = np.random.default_rng(7)
V = dynamics.SPEED_MPS


def _arc(states: np.ndarray, u: np.ndarray, t: float, v: float = V) -> np.ndarray:
    """Textbook circular arc for u != 0: centre-based form (v/u)(cos th0 - cos th1, sin th1 - sin th0)."""
    th0 = np.deg2rad(states[:, 2])
    th1 = th0 + u * t
    r = v / u
    return np.stack(
        [
            states[:, 0] + r * (np.cos(th0) - np.cos(th1)),
            states[:, 1] + r * (np.sin(th1) - np.sin(th0)),
            np.rad2deg(th1),
        ],
        axis=1,
    )


def _rk4(states: np.ndarray, u: np.ndarray, t: float, substeps: int = 2000) -> np.ndarray:
    x, h = states.copy(), t / substeps
    for _ in range(substeps):
        k1 = dynamics.f(x, u)
        k2 = dynamics.f(x + h / 2 * k1, u)
        k3 = dynamics.f(x + h / 2 * k2, u)
        k4 = dynamics.f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _states(n: int) -> np.ndarray:
    return np.c_[RNG.uniform(-15, 15, n), RNG.uniform(100, 250, n), RNG.uniform(-30, 30, n)]


@pytest.mark.parametrize("t", [0.1, 1.0, 4.0])
def test_step_follows_the_circular_arc_of_constant_yaw_rate(t: float) -> None:
    x = _states(64)
    u = RNG.uniform(-0.47, 0.47, 64)
    u[np.abs(u) < 1e-3] = 0.2
    got = dynamics.step(x, u, t)
    np.testing.assert_allclose(got, _arc(x, u, t), rtol=0, atol=1e-9)
    np.testing.assert_allclose(got, _rk4(x, u, t), rtol=0, atol=1e-8)


def test_arc_keeps_its_radius_v_over_u_around_its_centre() -> None:
    x = np.array([[2.0, 150.0, 10.0]])
    u = np.array([0.3])
    th0 = np.deg2rad(10.0)
    centre = np.array([2.0 + V / 0.3 * np.cos(th0), 150.0 - V / 0.3 * np.sin(th0)])  # left of the heading
    for t in np.linspace(0.1, 20.0, 7):
        p = dynamics.step(x, u, t)[0, :2]
        assert np.hypot(*(p - centre)) == pytest.approx(V / 0.3, abs=1e-9)


def test_zero_yaw_rate_is_a_straight_line_and_the_step_is_continuous_at_zero() -> None:
    x = _states(16)
    zero = dynamics.step(x, np.zeros(16), 2.0)
    th = np.deg2rad(x[:, 2])
    straight = x + np.c_[V * 2.0 * np.sin(th), V * 2.0 * np.cos(th), np.zeros(16)]
    np.testing.assert_allclose(zero, straight, atol=1e-12)
    np.testing.assert_allclose(dynamics.step(x, np.full(16, 1e-9), 2.0), zero, atol=1e-7)


def test_steps_compose_exactly_because_the_integration_is_exact() -> None:
    x, u = _states(8), RNG.uniform(-0.4, 0.4, 8)
    ten = x
    for _ in range(10):
        ten = dynamics.step(ten, u, dynamics.CONTROL_PERIOD_S)
    np.testing.assert_allclose(ten, dynamics.step(x, u, 10 * dynamics.CONTROL_PERIOD_S), atol=1e-10)


def test_positive_heading_moves_left_and_positive_yaw_rate_turns_left() -> None:
    d = dynamics.f(np.array([[0.0, 150.0, 10.0], [0.0, 150.0, -10.0]]), np.array([0.1, -0.1]))
    assert d[0, 0] > 0 > d[1, 0]  # px' = v sin(theta)
    assert d[0, 1] == pytest.approx(V * np.cos(np.deg2rad(10.0)))
    assert d[0, 2] == pytest.approx(np.rad2deg(0.1)) and d[1, 2] == pytest.approx(-np.rad2deg(0.1))


def test_per_aircraft_speed_scales_the_path_and_zero_speed_only_turns() -> None:
    x = np.array([[1.0, 120.0, 5.0]] * 3)
    u = np.full(3, 0.2)
    got = dynamics.step(x, u, 1.0, speed_mps=np.array([5.0, 2.5, 0.0]))
    assert np.allclose(got[1, :2] - x[1, :2], (got[0, :2] - x[0, :2]) / 2)
    assert np.allclose(got[2, :2], x[2, :2]) and got[2, 2] == pytest.approx(5.0 + np.rad2deg(0.2))


def test_f_and_step_on_torch_tensors_match_numpy_and_carry_gradients() -> None:
    x, u = _states(10), RNG.uniform(-0.4, 0.4, 10)
    xt = torch.tensor(x, requires_grad=True)
    ft = dynamics.f(xt, torch.tensor(u))
    np.testing.assert_allclose(ft.detach().numpy(), dynamics.f(x, u), atol=1e-12)
    st = dynamics.step(torch.tensor(x), torch.tensor(u), 0.1)
    np.testing.assert_allclose(st.numpy(), dynamics.step(x, u, 0.1), atol=1e-12)
    ft[:, 0].sum().backward()  # d(px')/d(theta_deg) = v cos(theta) * pi / 180
    assert xt.grad is not None
    np.testing.assert_allclose(
        xt.grad[:, 2].numpy(), V * np.cos(np.deg2rad(x[:, 2])) * np.pi / 180, atol=1e-12
    )


def test_failure_margin_is_b_minus_abs_px_and_the_edge_counts_as_failed() -> None:
    x = np.array([[0.0, 0, 0], [9.99, 0, 0], [-10.0, 0, 0], [12.0, 0, 0]])
    np.testing.assert_allclose(dynamics.failure_margin(x, 10.0), [10.0, 0.01, 0.0, -2.0], atol=1e-12)
    assert dynamics.failed(x, 10.0).tolist() == [False, False, True, True]
    assert dynamics.failed(torch.tensor(x), 10.0).tolist() == [False, False, True, True]


def test_mismatched_controls_are_one_line_errors() -> None:
    with pytest.raises(ValueError, match=r"`u` must be a scalar or of shape \(3,\); got shape \(2,\)"):
        dynamics.step(np.zeros((3, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="`dt` must be > 0 s; got 0"):
        dynamics.step(np.zeros((3, 3)), 0.0, dt=0)
