"""A grid reference BRT of a sampled policy: a semi-Lagrangian dynamic programme on (px, py, theta).

For each condition ``d`` and a regular grid of nodes ``x`` over the domain, with the policy's
yaw rate ``u(x, d)`` from the same ``PolicyField`` the neural solver uses::

    V(x, 0)      = l(x) = B - |px|
    V(x, s + dt) = min( l(x), V(x⁺, s) ),     x⁺ = step(x, u(x, d), dt)

where ``step`` is ``airsim.loop.dynamics.step``: the exact flow over ``dt`` with ``u`` held, i.e.
``x + f(x, u) dt + O(dt²)``. With ``dt = CONTROL_PERIOD_S = 0.1 s`` this is the sampled-data
closed loop that ``airsim.loop.rollout.run`` integrates (u held over each control period, failure
checked at every sample), so the grid differs from rollouts only by interpolation.
``V(x⁺, s)`` is trilinear between nodes and clamped at the grid's edges. The scheme is
monotone; its error is the interpolation error accumulated over ``T / dt`` steps.

The default grid is 121 x 9 x 121 nodes (px every 0.25 m at X = 15, py every 25 m over
[100, 300], theta every 0.5 deg): py matters only through the policy (f and l do not
depend on it), so it needs fewer nodes. ``x⁺`` and its interpolation stencil are the same at
every step, so each step is one gather: 100 steps on 2 x 121 x 9 x 121 nodes take ~1 s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from airsim.infra.errors import InputError
from airsim.loop import dynamics
from reachability.domain import ConditionTable, Domain
from reachability.interp import RegularGrid
from reachability.policy_field import PolicyField
from reachability.samples import PolicySamples
from reachability.sets import ReachableSet

GRID_SHAPE = (121, 9, 121)  # (px, py, theta) nodes of the reference
# The coarsest reference that can score a tube: px and theta need a node on the centreline and
# one within each half of the runway (5 nodes: every 7.5 m at X = 15, every 15 deg), py two
# nodes (it enters only through the policy). Coarser grids interpolate V between the domain's
# edges and say "IoU 1.000" of anything.
GRID_MIN = (5, 2, 5)


class GridBRT(ReachableSet):
    """``V(x, d)`` at the horizon on a regular grid per condition (``values (C, NX, NY, NT)`` [m]), trilinear between nodes."""

    def __init__(
        self, values: torch.Tensor, grid: RegularGrid, domain: Domain, table: ConditionTable, dt: float
    ) -> None:
        self.values = values.to(torch.float64)  # (C, NX, NY, NT)
        self.grid = grid
        self.domain = domain
        self.table = table
        self.dt = float(dt)

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        x = torch.from_numpy(states)  # (N, 3)
        return self.grid.interpolate(self.values, x, torch.tensor(row)).numpy()

    def mirrored(self) -> GridBRT:
        """The grid of the mirror image ``V'(px, py, theta) = V(-px, py, -theta)`` (a symmetric grid maps onto itself)."""
        return GridBRT(self.values.flip(1, 3), self.grid, self.domain, self.table, self.dt)


def grid_brt(
    policy: PolicySamples | PolicyField,
    shape: Sequence[int] = GRID_SHAPE,
    dt: float = dynamics.CONTROL_PERIOD_S,
    horizon_s: float | None = None,
) -> GridBRT:
    """Solve ``V(x, s + dt) = min(l(x), V(step(x, u(x, d), dt), s))`` from ``V(x, 0) = l(x)`` up to ``T``.

    ``policy`` is the sampled policy (or its field); ``shape`` the (px, py, theta) node counts
    over its domain; ``dt`` [s] must divide the horizon ``T`` (the domain's, by default).
    """
    shape = checked_shape(shape)
    field = policy if isinstance(policy, PolicyField) else PolicyField.from_samples(policy)
    domain = field.domain
    T = domain.horizon_s if horizon_s is None else float(horizon_s)
    if not dt > 0:
        raise InputError(f"`dt` must be > 0 s; got {dt}.")
    steps = round(T / dt)
    if steps < 1 or not math.isclose(steps * dt, T, rel_tol=1e-9, abs_tol=1e-9):
        raise InputError(f"`dt` must divide the horizon {T:g} s into whole steps; got {dt}.")
    grid = RegularGrid(domain.lower, domain.upper, shape)
    nodes = grid.nodes().to(field.values.device)  # (NX, NY, NT, 3)
    c = len(field.table)
    cond = torch.arange(c).view(c, 1, 1, 1).expand(c, *grid.shape)  # (C, NX, NY, NT)
    x = nodes.expand(c, *grid.shape, 3)  # (C, NX, NY, NT, 3)
    u = field(x, cond)  # (C, NX, NY, NT) [rad/s]
    x_next = dynamics.step(x, u, dt)  # (C, NX, NY, NT, 3)
    idx, w = grid.stencil(x_next, cond)  # (P, 8) each, P = C NX NY NT
    margin = dynamics.failure_margin(x, domain.half_width_m).reshape(-1)  # (P,) l(x) [m]
    v = margin.clone()
    for _ in range(steps):
        v = torch.minimum(margin, (v[idx] * w).sum(dim=-1))  # (P,)
    return GridBRT(v.reshape(c, *grid.shape), grid, domain, field.table, dt)


def checked_shape(shape: Sequence[int]) -> tuple[int, int, int]:
    """``shape`` as three node counts of at least ``GRID_MIN``; a coarser grid cannot score a tube."""
    try:
        counts = tuple(int(n) for n in shape)
    except (TypeError, ValueError):
        raise InputError(f"`shape` must be three node counts (px, py, theta); got {shape!r}.") from None
    if len(counts) != 3:
        raise InputError(f"`shape` must be three node counts (px, py, theta); got {counts}.")
    if any(n < m for n, m in zip(counts, GRID_MIN, strict=True)):
        lo = " x ".join(map(str, GRID_MIN))
        raise InputError(
            f"`shape` must have at least {lo} nodes along (px, py, theta) to score a tube; got "
            f"{' x '.join(map(str, counts))}."
        )
    return counts  # type: ignore[return-value]
