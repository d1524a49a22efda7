"""Speed as a fourth state: the sampled speed pipeline, and its exact reference by simulation.

The speed pipeline (VBC + detector + ``safety.SpeedFallback``) steers with the VBC's ``u`` and
slows at ``a`` [m/s^2] on the frames the detector flags, so its state is ``(px, py, theta, v)``::

    px' = v sin(theta),  py' = v cos(theta),  theta_deg' = rad2deg(u(x, d)),  v' = -a phi(x, d) [v > 0]

The image, so ``u`` and the flag, depends on ``(px, py, theta)`` and the condition only, not on
``v``: the VBC's policy samples and the detector's flags on their renders are all the policy
there is (no new renders). ``phi`` is the multilinear interpolant of the 0/1 flags between grid
nodes (the share of flagged corners), as ``u`` is of the yaw rates. ``SpeedFlowBRT`` simulates
that closed loop sampled as ``airsim.loop.rollout.run`` does (the flag lowers the speed held over the
frame, then the frame is integrated exactly), so ``V(x, v, d) = min over k of l(x_k)``; its
3-state queries answer at the start speed ``v0``, the tube the paper compares with the VBC's.
"""

from __future__ import annotations

import hashlib
import math
from typing import Any

import numpy as np
import torch

from airsim.infra.errors import InputError
from airsim.loop import dynamics
from reachability.domain import ConditionTable, Domain
from reachability.policy_field import PolicyField
from reachability.samples import PolicySamples
from reachability.sets import Condition, ReachableSet

CHUNK = 65536  # states simulated at once


class SpeedPolicy:
    """The speed pipeline as fields: yaw rate ``u(x, d)`` [rad/s], flag share ``phi(x, d)`` in [0, 1], deceleration ``a``."""

    def __init__(self, u: PolicyField, flags: PolicyField, decel_mps2: float, v0: float = dynamics.SPEED_MPS):
        if not (math.isfinite(decel_mps2) and decel_mps2 >= 0):
            raise InputError(f"`decel_mps2` must be a finite deceleration >= 0 [m/s^2]; got {decel_mps2}.")
        if not (math.isfinite(v0) and v0 > 0):
            raise InputError(f"`v0` must be a finite start speed > 0 [m/s]; got {v0}.")
        same_grid = (flags.grid.shape, flags.grid.lower, flags.grid.upper) == (
            u.grid.shape,
            u.grid.lower,
            u.grid.upper,
        )
        if not same_grid or flags.table.names != u.table.names:
            raise InputError(
                f"`flags` must share the yaw rates' grid {u.grid.shape} and conditions {u.table.names}; "
                f"got {flags.grid.shape}, {flags.table.names}."
            )
        lo, hi = float(flags.values.min()), float(flags.values.max())
        if lo < 0 or hi > 1:
            raise InputError(f"`flags` must hold values in [0, 1]; got [{lo:g}, {hi:g}].")
        self.u, self.flags = u, flags
        self.decel_mps2, self.v0 = float(decel_mps2), float(v0)
        self.domain: Domain = u.domain
        self.table: ConditionTable = u.table

    @classmethod
    def from_samples(
        cls, samples: PolicySamples, flags: np.ndarray, decel_mps2: float, v0: float = dynamics.SPEED_MPS
    ) -> SpeedPolicy:
        """The pipeline of grid ``samples`` (the VBC's) with the detector's ``flags`` (N,) bool on their renders."""
        flag = flag_field(samples, flags)  # checks the flags against the samples
        return cls(PolicyField.from_samples(samples), flag, decel_mps2, v0)

    def digest(self) -> str:
        """Hash of the fields, the rule and the domain: what a tube of this policy was computed from."""
        h = hashlib.sha256(self.u.values.cpu().numpy().tobytes())
        h.update(self.flags.values.cpu().numpy().tobytes())
        h.update(repr((self.decel_mps2, self.v0, self.domain.to_json(), self.table.to_json())).encode())
        return h.hexdigest()[:16]

    def flagged_fraction(self) -> float:
        """Share of grid nodes the detector flags."""
        return float(self.flags.values.mean())

    def f(self, states: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Time derivative (B, 4) [m/s, m/s, deg/s, m/s^2] of states (B, 4) (px, py, theta, v) under the fields."""
        x3, v = states[:, :3], states[:, 3]
        u = self.u(x3, cond).to(states.dtype)  # (B,)
        phi = self.flags(x3, cond).to(states.dtype)  # (B,)
        dx = dynamics.f(x3, u, v)  # (B, 3)
        dv = -self.decel_mps2 * phi * (v > 0).to(states.dtype)  # (B,)
        return torch.cat([dx, dv[:, None]], dim=1)


def flag_field(samples: PolicySamples, flags: np.ndarray) -> PolicyField:
    """The detector's 0/1 flags (N,) on grid ``samples`` as a field: multilinear between nodes (the share flagged)."""
    f = np.asarray(flags)
    if f.shape != (len(samples),) or f.dtype != bool:
        raise InputError(
            f"`flags` must be ({len(samples)},) bool, one per sample; got shape {f.shape}, dtype {f.dtype}."
        )
    if samples.grid_shape is None:
        raise InputError("`samples` must be grid samples (grid_shape set) for a field of flags.")
    u = PolicyField.from_samples(samples)
    values = torch.from_numpy(f.astype(np.float64).reshape(len(samples.condition_names), *samples.grid_shape))
    return PolicyField(values, u.grid, u.domain, u.table)


def speed_margins(
    policy: SpeedPolicy,
    x0: torch.Tensor,
    cond: torch.Tensor,
    dt: float,
    steps: int,
    every_step: bool = False,
) -> torch.Tensor:
    """Running minimum of ``l`` along the speed pipeline's sampled loop from ``x0`` (n, 4) [m, m, deg, m/s].

    Each frame the flag share lowers the speed held over it, ``v <- max(v - a phi dt, 0)``, and
    the frame is integrated exactly at that speed (``airsim.loop.rollout.run`` with a
    ``SpeedFallback``). Returns (n, 1) at the end, or (n, steps + 1) with ``every_step``.
    """
    B = policy.domain.half_width_m
    grid = policy.u.grid  # the flags share it (``flag_field``): one stencil serves both fields
    u_flat, f_flat = policy.u.values.reshape(-1), policy.flags.values.reshape(-1)
    out = torch.empty(len(x0), steps + 1 if every_step else 1, dtype=torch.float64)
    for i in range(0, len(x0), CHUNK):
        x, c = x0[i : i + CHUNK, :3].to(torch.float64), cond[i : i + CHUNK]
        v = x0[i : i + CHUNK, 3].to(torch.float64)
        m = dynamics.failure_margin(x, B)  # (m,) l(x_0)
        if every_step:
            out[i : i + CHUNK, 0] = m
        for k in range(1, steps + 1):
            idx, w = grid.stencil(x, c)
            v = torch.clamp(v - policy.decel_mps2 * dt * (f_flat[idx] * w).sum(-1), min=0.0)
            x = dynamics.step(x, (u_flat[idx] * w).sum(-1), dt, v)
            m = torch.minimum(m, dynamics.failure_margin(x, B))
            if every_step:
                out[i : i + CHUNK, k] = m
        if not every_step:
            out[i : i + CHUNK, 0] = m
    return out


class SpeedFlowBRT(ReachableSet):
    """The exact reference of the speed pipeline: ``V(x, v, d)`` by simulating its sampled loop; 3-state queries at ``v0``."""

    def __init__(self, policy: SpeedPolicy, dt: float = dynamics.CONTROL_PERIOD_S) -> None:
        T = policy.domain.horizon_s
        steps = round(T / dt)
        if not dt > 0 or steps < 1 or not math.isclose(steps * dt, T, abs_tol=1e-9):
            raise InputError(f"`dt` must divide the horizon {T:g} s into whole steps; got {dt}.")
        self.policy, self.domain, self.table = policy, policy.domain, policy.table
        self.dt, self.steps = float(dt), steps

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        return self.values_at_speed(states, np.full(len(states), self.policy.v0), row)

    def values_at_speed(self, states: np.ndarray, speed_mps: np.ndarray, row: int) -> np.ndarray:
        """``V`` (N,) [m] at states (N, 3) with start speeds (N,) [m/s], condition row ``row``."""
        x = torch.from_numpy(np.concatenate([states, np.asarray(speed_mps, np.float64)[:, None]], axis=1))
        c = torch.full((len(x),), row, dtype=torch.long)
        return speed_margins(self.policy, x, c, self.dt, self.steps)[:, -1].numpy()

    def value4(self, states: Any, speed_mps: Any, condition: Condition) -> np.ndarray:
        """``V(x, v, d)`` (N,) [m] of states (N, 3) in the domain and start speeds (N,) in [0, v0]."""
        x = self.domain.check(states)
        v = checked_speeds(speed_mps, len(x), self.policy.v0)
        return self.values_at_speed(x, v, self.table.index(condition))


def checked_speeds(speed_mps: Any, n: int, v0: float) -> np.ndarray:
    """Start speeds (n,) [m/s] in [0, v0] from a scalar or an array, or a one-line error naming the first bad one."""
    v = np.broadcast_to(np.asarray(speed_mps, np.float64), (n,)).copy()
    if not np.isfinite(v).all() or (v < 0).any() or (v > v0 + 1e-9).any():
        bad = v[~(np.isfinite(v) & (v >= 0) & (v <= v0 + 1e-9))][0]
        raise InputError(f"`speed_mps` must be finite speeds in [0, {v0:g}] m/s; got {bad:g}.")
    return v
