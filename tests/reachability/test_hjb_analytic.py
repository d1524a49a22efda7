"""The HJB-VI residual against closed-form value functions of constant-steering policies with theta != 0.

Under a constant yaw rate ``u`` the closed loop is a circular arc (a line when ``u = 0``), so
``V(x, t) = B - max over s in [0, t] of |px(s)|`` is known exactly; ``|px(s)|`` peaks at an end of
``[0, t]`` or where the heading crosses 0. ``hjb_residual`` must be ~0 on it away from its kinks,
and clearly nonzero on the value of the time-reversed motion or with a sign or unit bug in ``f``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import pytest
import torch

from airsim.loop import dynamics
from reachability import sample_state_policy
from reachability.hjb import hjb_residual
from reachability.policy_field import PolicyField
from reachability.value_net import Architecture, Normalisation, ValueNet
from tests.reachability.test_grid import Constant

V_MPS = dynamics.SPEED_MPS
KINK_GAP_M = 0.05  # points whose two largest |px| candidates are closer than this are left out
U_CASES = [0.0, 0.03, -0.05]  # yaw rates [rad/s]: a straight line and arcs that turn up to 29 deg in T
_true_f = dynamics.f  # the real f, kept for the bugged copies below


class AnalyticValue(ValueNet):
    """``V(x, t) = B - max_{s in [0, t]} |px(direction * s)|`` of the constant yaw rate ``u`` [rad/s].

    ``direction = -1`` is the value of the time-reversed motion (the wrong candidate). The weights
    of the base class are unused: only ``norm`` (``half_width_m``, read by ``hjb_residual``) matters.
    """

    def __init__(self, norm: Normalisation, u: float, direction: float = 1.0) -> None:
        super().__init__(Architecture(hidden=1, layers=1), norm)
        self.u, self.direction = u, direction

    def candidates(self, states: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``|px(s)|`` (B, 3) [m] at s = 0, s = t and where the heading crosses 0 (0 when that is not in [0, t])."""
        px, th0 = states[:, 0], states[:, 2] * (math.pi / 180.0)
        w = self.direction * self.u  # yaw rate along the path [rad/s]
        if w == 0.0:
            end = px + self.direction * V_MPS * torch.sin(th0) * t
            return torch.stack([px.abs(), end.abs(), torch.zeros_like(px)], dim=1)
        end = px + (self.direction * V_MPS / w) * (torch.cos(th0) - torch.cos(th0 + w * t))
        s_star = -th0 / w  # (B,) where theta(s) = 0: px(s) is extremal there
        turn = (px + (self.direction * V_MPS / w) * (torch.cos(th0) - 1.0)).abs()
        inside = (s_star > 0) & (s_star < t)
        return torch.stack([px.abs(), end.abs(), torch.where(inside, turn, torch.zeros_like(turn))], dim=1)

    def forward(self, states: torch.Tensor, t: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        return self.norm.half_width_m - self.candidates(states, t).amax(dim=1)  # (B,)


def _setup(u: float) -> tuple[PolicyField, Normalisation, torch.Tensor]:
    """The constant policy's field on KMWH, its normalisation and condition parameters (1, k)."""
    s = sample_state_policy(Constant(u), "KMWH", ["morning-clear"], grid=(3, 2, 3))
    return PolicyField.from_samples(s), Normalisation.of(s.domain, s.table), torch.from_numpy(s.table.params)


def _points(model: AnalyticValue, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Uniform (x, t, c) in float64 with 2 <= |theta| <= 30 deg, away from the kinks of ``model``'s V."""
    g = torch.Generator().manual_seed(seed)
    X = model.norm.px_scale_m
    r = torch.rand(n, 5, generator=g, dtype=torch.float64)
    theta = (2.0 + 28.0 * r[:, 2]) * torch.where(r[:, 3] < 0.5, -1.0, 1.0)
    x = torch.stack([X * (2 * r[:, 0] - 1), 100.0 + 200.0 * r[:, 1], theta], dim=1)
    t = model.norm.horizon_s * r[:, 4]
    top2 = model.candidates(x, t).topk(2, dim=1).values  # (n, 2)
    keep = (top2[:, 0] - top2[:, 1] > KINK_GAP_M) & (top2[:, 0] > KINK_GAP_M)
    return x[keep], t[keep], torch.zeros(int(keep.sum()), dtype=torch.long)


def _residual(u: float, direction: float = 1.0, n: int = 4096) -> torch.Tensor:
    """``hjb_residual`` (M,) [m/s] of the analytic value of ``u`` (or its time reversal) at fresh points."""
    field, norm, params = _setup(u)
    model = AnalyticValue(norm, u, direction)
    x, t, c = _points(model, n, seed=0)
    assert len(x) > n // 2  # the kink filter keeps most points
    r, _ = hjb_residual(model, field, params, x, t, c)
    return r.detach()


def _flipped_px(states: Any, u: Any, speed_mps: Any = V_MPS) -> Any:
    """``f`` with the sign of ``px' = v sin(theta)`` flipped."""
    out = _true_f(states, u, speed_mps)
    return torch.stack([-out[..., 0], out[..., 1], out[..., 2]], dim=-1)


def _negated(states: Any, u: Any, speed_mps: Any = V_MPS) -> Any:
    """``-f``: the same residual as flipping the sign of ``grad_x V . f`` in ``hjb_residual``."""
    return -_true_f(states, u, speed_mps)


def _theta_in_radians(states: Any, u: Any, speed_mps: Any = V_MPS) -> Any:
    """``f`` reading theta as radians: ``sin(theta_deg)`` instead of ``sin(theta_deg * pi / 180)``."""
    out = _true_f(states, u, speed_mps)
    th = states[..., 2]
    return torch.stack([speed_mps * torch.sin(th), speed_mps * torch.cos(th), out[..., 2]], dim=-1)


def _yaw_in_rad_per_s(states: Any, u: Any, speed_mps: Any = V_MPS) -> Any:
    """``f`` returning ``theta' = u`` [rad/s] where the state's theta is in degrees."""
    out = _true_f(states, u, speed_mps)
    return torch.stack([out[..., 0], out[..., 1], out[..., 2] * (math.pi / 180.0)], dim=-1)


@pytest.mark.parametrize("u", U_CASES)
def test_residual_vanishes_on_the_closed_form_value(u: float) -> None:
    """The exact value of a constant yaw rate solves the HJB-VI: |r| ~ 0 (float64) wherever V is smooth."""
    r = _residual(u)
    assert r.abs().max().item() < 1e-6 * V_MPS, r.abs().max().item()


@pytest.mark.parametrize("u", U_CASES)
def test_time_reversed_value_leaves_a_large_residual(u: float) -> None:
    """The value of the reversed motion (px - v sin(theta) s for u = 0) is no solution: most |r| > 0.1 m/s."""
    r = _residual(u, direction=-1.0)
    assert (r.abs() > 0.1).float().mean().item() > 0.6


@pytest.mark.parametrize(
    ("bug", "u"),
    [
        (_flipped_px, 0.0),
        (_flipped_px, 0.03),
        (_negated, 0.0),
        (_negated, 0.03),
        (_theta_in_radians, 0.0),
        (_yaw_in_rad_per_s, 0.03),
    ],
    ids=["px-sign-line", "px-sign-arc", "grad-f-sign-line", "grad-f-sign-arc", "theta-radians", "yaw-rad"],
)
def test_a_dynamics_bug_leaves_a_large_residual(
    bug: Callable[..., Any], u: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A sign or unit error in f (as hjb_residual sees it) must break the closed-form solution: the guard has teeth."""
    monkeypatch.setattr(dynamics, "f", bug)
    r = _residual(u)
    assert (r.abs() > 0.1).float().mean().item() > 0.4
