"""The exact BRT of a sampled policy along its characteristics: simulate the field's closed loop from each query.

A fixed policy makes the HJB-VI a transport equation, whose characteristics are the closed
loop's trajectories. So ``V`` at a state is computable exactly, point by point::

    x_0 = x,   x_{k+1} = step(x_k, u(x_k, d), dt),   V(x, d) = min over k <= T / dt of l(x_k)

with ``u`` the same ``PolicyField`` the NRT and the grid read, ``step`` the exact flow with
``u`` held over ``dt = CONTROL_PERIOD_S`` (the sampled-data loop of ``airsim.loop.rollout.run``)
and ``l(x) = B - |px|``. Nothing is interpolated but the policy, so this is the reference
without discretisation error: the grid's trilinear interpolation of ``V`` smears the fine
structure a vision policy gives ``V`` (its IoU against this converges as its py nodes grow).
A query costs one vectorised rollout per state (about 30 us on this CPU), so the comparison
cells of ``ReachableSet.compare`` (115,200 safe starts) take a few seconds per condition; the
last query's values are kept, since comparisons ask for the same cells again.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import torch

from airsim.infra.errors import InputError
from airsim.loop import dynamics
from reachability.policy_field import PolicyField
from reachability.samples import PolicySamples
from reachability.sets import ReachableSet

CHUNK = 65536  # states simulated at once


class FlowBRT(ReachableSet):
    """``V(x, d)`` at the horizon by simulating the sampled policy's closed loop from ``x`` (exact, no grid)."""

    def __init__(self, field: PolicyField, dt: float = dynamics.CONTROL_PERIOD_S) -> None:
        steps = round(field.domain.horizon_s / dt)
        if not dt > 0 or steps < 1 or not math.isclose(steps * dt, field.domain.horizon_s, abs_tol=1e-9):
            raise InputError(
                f"`dt` must divide the horizon {field.domain.horizon_s:g} s into whole steps; got {dt}."
            )
        self.field = field
        self.domain = field.domain
        self.table = field.table
        self.dt = float(dt)
        self.steps = steps
        self._last: tuple[tuple[int, bytes], np.ndarray] | None = None  # comparisons re-query the same cells

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        key = (row, hashlib.sha1(np.ascontiguousarray(states).tobytes()).digest())
        if self._last is not None and self._last[0] == key:
            return self._last[1].copy()
        out = self._simulate(states, row)
        self._last = (key, out)
        return out.copy()

    def _simulate(self, states: np.ndarray, row: int) -> np.ndarray:
        x = torch.from_numpy(np.asarray(states, np.float64))  # (n, 3)
        c = torch.full((len(x),), row, dtype=torch.long)
        return closed_loop_margins(self.field, x, c, self.dt, self.steps)[:, -1].numpy()


def closed_loop_margins(
    field: PolicyField, x0: torch.Tensor, cond: torch.Tensor, dt: float, steps: int, every_step: bool = False
) -> torch.Tensor:
    """Running minimum of ``l`` along the field's closed loop from ``x0`` (n, 3), conditions (n,).

    Returns (n, 1) at the end, or (n, steps + 1) at every step with ``every_step`` (float64 [m]).
    """
    B = field.domain.half_width_m
    out = torch.empty(len(x0), steps + 1 if every_step else 1, dtype=torch.float64)
    for i in range(0, len(x0), CHUNK):
        x, c = x0[i : i + CHUNK].to(torch.float64), cond[i : i + CHUNK]
        v = dynamics.failure_margin(x, B)  # (m,) l(x_0)
        if every_step:
            out[i : i + CHUNK, 0] = v
        for k in range(1, steps + 1):
            x = dynamics.step(x, field(x, c), dt)
            v = torch.minimum(v, dynamics.failure_margin(x, B))
            if every_step:
                out[i : i + CHUNK, k] = v
        if not every_step:
            out[i : i + CHUNK, 0] = v
    return out


def flow_brt(policy: PolicySamples | PolicyField, dt: float = dynamics.CONTROL_PERIOD_S) -> FlowBRT:
    """The exact reference of ``policy`` (its samples or field): ``V`` by simulating its closed loop."""
    return FlowBRT(policy if isinstance(policy, PolicyField) else PolicyField.from_samples(policy), dt)
