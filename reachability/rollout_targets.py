"""Values of the sampled policy's closed loop at random points: supervision for the NRT that costs no renders.

The HJB-VI residual pins ``V`` down only through its derivatives, and where the vision
policy makes trajectories part (one recovers, its neighbour a metre away leaves the runway)
``V`` has a cliff that a smooth network blurs, moving the zero level set. The closed loop
of the *sampled* policy is cheap to simulate (the ``PolicyField``, no rendering), and one
trajectory from ``x_0`` gives ``V`` at every time to go along it::

    x_{k+1} = step(x_k, u(x_k, d), dt),   V(x_0, d, k dt) = min over j <= k of l(x_j)

the sampled-data value that ``reachability.references.exact`` computes at ``T``. A pool of such
trajectories from uniform starts (past the domain's edges as the collocation points go)
is simulated once; ``draw`` picks (start, condition, step) triples with ``k dt <= t_max``.
The pool depends only on the field and its seed, so a resumed run rebuilds it exactly.
"""

from __future__ import annotations

import math

import torch

from airsim.infra.errors import InputError
from airsim.loop import dynamics
from reachability.collocation import sample_points
from reachability.policy_field import PolicyField
from reachability.references.exact import closed_loop_margins


class RolloutTargets:
    """A pool of ``n`` closed-loop trajectories of ``field``: starts (n, 3), conditions (n,), values (n, K + 1)."""

    def __init__(
        self,
        field: PolicyField,
        n: int,
        seed: int,
        beyond: tuple[float, float, float] = (0.0, 0.0, 0.0),
        dt: float = dynamics.CONTROL_PERIOD_S,
    ) -> None:
        T = field.domain.horizon_s
        steps = round(T / dt)
        if n < 1:
            raise InputError(f"`n` must be >= 1 trajectories; got {n}.")
        if not dt > 0 or steps < 1 or not math.isclose(steps * dt, T, abs_tol=1e-9):
            raise InputError(f"`dt` must divide the horizon {T:g} s into whole steps; got {dt}.")

        gen = torch.Generator().manual_seed(seed)
        x0, _, c = sample_points(field.to("cpu"), n, 0.0, gen, beyond)
        self.starts, self.conditions, self.dt, self.steps = x0, c, float(dt), steps
        self.values = closed_loop_margins(
            field.to("cpu"), x0, c, dt, steps, every_step=True
        ).float()  # (n, K+1) m

    def __len__(self) -> int:
        return len(self.starts)

    def draw(
        self, n: int, t_max: float, gen: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``n`` random (state (n, 3), time to go (n,) [s], condition (n,), value (n,) [m]) with t <= t_max."""
        k_max = min(self.steps, math.floor(t_max / self.dt + 1e-9))
        idx = torch.randint(len(self), (n,), generator=gen)  # (n,)
        k = torch.randint(k_max + 1, (n,), generator=gen)  # (n,)
        return self.starts[idx], k.float() * self.dt, self.conditions[idx], self.values[idx, k]
