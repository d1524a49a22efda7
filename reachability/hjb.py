"""The avoid HJB variational inequality of a fixed policy, and the NRT's loss on a batch.

With ``t`` the time to go, the value of the closed loop ``x' = f(x, u(x, d))`` solves::

    0 = min{ grad_x V . f(x, u(x, d)) - D_t V,  l(x) - V }            (HJB-VI, avoid, no control)

and DeepReach fits ``V`` by minimising, on collocation points ``(x, d, t)``::

    L = L_ham + lambda_init L_init + lambda_sup L_sup
    L_ham  = mean |min{grad_x V . f - D_t V, l - V}|
    L_init = mean |V(x, d, 0) - l(x)|                  (vanilla form only; exact-boundary has V(., 0) = l)
    L_sup  = mean |V(x, d, t) - V_rollout(x, d, t)|    (rollout supervision, when targets are given)
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from airsim.loop import dynamics
from reachability.policy_field import PolicyField
from reachability.value_net import ValueNet


def hjb_residual(
    model: ValueNet,
    field: PolicyField,
    params: torch.Tensor,
    states: torch.Tensor,
    t: torch.Tensor,
    cond: torch.Tensor,
    create_graph: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``r = min{grad_x V . f(x, u(x, d)) - D_t V, l(x) - V}`` (B,) [m/s, m] and ``V`` (B,) [m].

    ``states`` (B, 3) raw (px m, py m, theta deg), ``t`` (B,) time to go [s], ``cond`` (B,)
    condition indices into ``params`` (C, k). ``r = 0`` where V solves the HJB-VI.
    """
    x = states.detach().requires_grad_(True)  # (B, 3)
    tt = t.detach().requires_grad_(True)  # (B,)
    v = model(x, tt, params[cond])  # (B,)
    dv_dx, dv_dt = torch.autograd.grad(v.sum(), (x, tt), create_graph=create_graph)  # (B, 3), (B,)
    with torch.no_grad():
        u = field(x.detach(), cond).to(x.dtype)  # (B,) [rad/s]
        fx = dynamics.f(x.detach(), u)  # (B, 3) [m/s, m/s, deg/s]
        margin = dynamics.failure_margin(x.detach(), model.norm.half_width_m)  # (B,) l(x) [m]
    ham = (dv_dx * fx).sum(dim=-1)  # (B,) grad_x V . f
    return torch.minimum(ham - dv_dt, margin - v), v


class Losses(NamedTuple):
    """The terms of one step's loss (scalars), by name: what the history and the progress bar show."""

    total: torch.Tensor
    ham: torch.Tensor
    init: torch.Tensor
    sup: torch.Tensor


def nrt_loss(
    model: ValueNet,
    field: PolicyField,
    params: torch.Tensor,
    points: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    *,
    vanilla: bool,
    init_weight: float,
    supervised: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
    supervise_weight: float = 1.0,
) -> Losses:
    """``L = L_ham + init_weight L_init + supervise_weight L_sup`` on collocation ``points`` (x (P, 3), t (P,), c (P,)).

    ``supervised`` is ``(x (S, 3), t (S,), c (S,), V_rollout (S,))`` of rollout targets, or None.
    ``L_init`` counts the points with ``t = 0`` (vanilla form only).
    """
    x, t, c = points
    zero = torch.zeros((), device=x.device)
    r, v = hjb_residual(model, field, params, x, t, c, create_graph=True)  # (P,), (P,)
    l_ham = r.abs().mean()
    l_init = zero
    if vanilla:
        at0 = t == 0
        margin = dynamics.failure_margin(x, model.norm.half_width_m)  # (P,) l(x) [m]
        l_init = (v[at0] - margin[at0]).abs().mean() if at0.any() else zero
    l_sup = zero
    if supervised is not None:
        xs, ts, cs, vs = supervised
        l_sup = (model(xs, ts, params[cs]) - vs).abs().mean()
    total = l_ham + (init_weight * l_init if vanilla else 0.0) + supervise_weight * l_sup
    return Losses(total, l_ham, l_init, l_sup)
