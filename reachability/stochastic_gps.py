"""The GPS pipeline's tube over its noise: the union over K noise draws of its sampled stochastic loop.

The GPS pipeline steers by the VBC's ``u(x, d)`` on frames the detector passes and by the
P-controller on a fresh GPS reading ``(px, theta) + N(0, diag(std^2))`` on flagged ones, a new
draw every frame. One frozen draw per grid node (``safety.pipeline.pipeline_samples``, the
input of the three-state NRT) is the tube of one smooth noise field, not of that loop. Here the
loop itself is simulated, without renders, from every queried start ``K`` times with
independent per-frame noise::

    x_{k+1} = step(x_k, u_k),  u_k = p_control((px, theta)_k + std * n_k)  if phi(x_k) >= 1/2  else u(x_k, d)
    V_K(x, d) = min over the K draws of min over k of l(x_k)

``phi`` is the interpolated 0/1 flag field (``reachability.speed.pipeline.flag_field``), thresholded as a
detector's flag is. A start is in the tube when any of its K noisy runs leaves the runway, so
the tube holds the starts that fail with probability about 1/K or more; the draws are seeded
per (seed, draw) so a query is reproducible. Its false-safe rate is checked on rollouts of the
rendered stochastic pipeline (``reachability.verify``, then ``rescore``).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence

import numpy as np
import torch

from airsim.infra.errors import InputError
from airsim.loop import dynamics
from airsim.taxinet.controller import p_control
from reachability.policy_field import PolicyField
from reachability.sets import ReachableSet

CHUNK = 32768  # starts simulated at once


class StochasticGPSBRT(ReachableSet):
    """``V_K(x, d)``: the worst of ``draws`` noisy runs of the GPS pipeline's sampled loop from each start."""

    def __init__(
        self,
        u: PolicyField,
        flags: PolicyField,
        std: Sequence[float] = (1.0, 1.0),
        draws: int = 8,
        seed: int = 0,
        dt: float = dynamics.CONTROL_PERIOD_S,
    ) -> None:
        T = u.domain.horizon_s
        steps = round(T / dt)
        if not dt > 0 or steps < 1 or not math.isclose(steps * dt, T, abs_tol=1e-9):
            raise InputError(f"`dt` must divide the horizon {T:g} s into whole steps; got {dt}.")
        if draws < 1:
            raise InputError(f"`draws` must be >= 1 noise draws per start; got {draws}.")
        self.std = np.asarray(std, np.float64).reshape(2)
        if not np.isfinite(self.std).all() or (self.std < 0).any():
            raise InputError(f"`std` must be two finite deviations >= 0 (m, deg); got {tuple(std)}.")
        if flags.grid.shape != u.grid.shape or flags.table.names != u.table.names:
            raise InputError(
                f"`flags` must share the yaw rates' grid {u.grid.shape}; got {flags.grid.shape}."
            )
        self.u, self.flags = u, flags
        self.domain, self.table = u.domain, u.table
        self.draws, self.seed, self.dt, self.steps = int(draws), int(seed), float(dt), steps
        self._last: tuple[tuple[int, bytes], np.ndarray] | None = None  # comparisons re-query the same cells

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        key = (row, hashlib.sha1(np.ascontiguousarray(states).tobytes()).digest())
        if self._last is not None and self._last[0] == key:
            return self._last[1].copy()
        out = np.full(len(states), np.inf)
        for k in range(self.draws):
            rng = np.random.default_rng([self.seed, row, k])
            for i in range(0, len(states), CHUNK):
                x = states[i : i + CHUNK]
                out[i : i + CHUNK] = np.minimum(out[i : i + CHUNK], self._run(x, row, rng))
        self._last = (key, out)
        return out.copy()

    def _run(self, x0: np.ndarray, row: int, rng: np.random.Generator) -> np.ndarray:
        """Running minimum of ``l`` (n,) along one noisy run from each of ``x0`` (n, 3)."""
        B = self.domain.half_width_m
        x = torch.from_numpy(np.asarray(x0, np.float64))
        c = torch.full((len(x),), row, dtype=torch.long)
        u_flat, f_flat = self.u.values.reshape(-1), self.flags.values.reshape(-1)
        m = dynamics.failure_margin(x, B)
        for _ in range(self.steps):
            noise = (
                rng.standard_normal((len(x), 2)) * self.std
            )  # a fresh reading for every aircraft, every frame
            idx, w = self.u.grid.stencil(x, c)  # one stencil for both fields
            u = (u_flat[idx] * w).sum(-1).numpy()
            flagged = ((f_flat[idx] * w).sum(-1) >= 0.5).numpy()
            if flagged.any():
                xn = x.numpy()
                est = np.stack([xn[:, 0] + noise[:, 0], xn[:, 2] + noise[:, 1]], axis=1)
                u = np.where(flagged, p_control(est), u)
            x = dynamics.step(x, torch.from_numpy(u), self.dt)
            m = torch.minimum(m, dynamics.failure_margin(x, B))
        return m.numpy()
