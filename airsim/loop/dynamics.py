"""Taxi dynamics of the aircraft on the runway, its failure set, and the exact integrator.

State ``x = (px [m], py [m], theta [deg])`` (cross-track error, positive left of the
centreline; down-track position; heading error, positive counter-clockwise = toward the left),
control ``u`` = yaw rate [rad/s], speed ``v`` [m/s]::

    px' = v sin(theta),   py' = v cos(theta),   theta_deg' = rad2deg(u)

The failure set is ``O = {|px| >= B}`` with margin ``l(x) = B - |px|`` (negative inside ``O``),
``B`` being the runway's ``half_width_m``.

The controller holds ``u`` constant over one control period of ``CONTROL_PERIOD_S = 0.1 s``
(10 Hz; the paper is silent on it), and ``step`` integrates that period exactly: for constant
``u`` the path is a circular arc of radius ``v / u`` (a straight line when ``u = 0``), written
in one formula that is continuous through ``u = 0``::

    theta(dt) = theta0 + u dt
    px(dt) = px0 + v dt sinc(u dt / 2) sin(theta0 + u dt / 2)
    py(dt) = py0 + v dt sinc(u dt / 2) cos(theta0 + u dt / 2)

with ``sinc(a) = sin(a) / a`` (``sinc(0) = 1``), angles in radians. So there is no
integration error at any step size and ``DT_S = CONTROL_PERIOD_S``.

Every function is batched over leading axes and works on numpy arrays and on torch tensors
(``f`` and ``failure_margin`` are what the reachability trainer differentiates through).
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any, TypeVar

import numpy as np

from airsim.infra.errors import InputError

CONTROL_PERIOD_S = 0.1  # the controller runs at 10 Hz: one image, one estimate, one u per period
DT_S = CONTROL_PERIOD_S  # integration step; `step` is exact for constant u, so one step per period
SPEED_MPS = 5.0  # taxi speed v of the paper
WHEELBASE_M = 5.0  # L: yaw rate = (v / L) tan(steering) and v / L = 1 at the taxi speed

Array = TypeVar("Array")  # np.ndarray or torch.Tensor


def _xp(x: Any) -> ModuleType:
    """The array namespace of ``x``: torch for tensors, numpy otherwise (torch is imported only if used)."""
    if type(x).__module__.startswith("torch"):
        import torch

        return torch
    return np


def f(states: Array, u: Any, speed_mps: Any = SPEED_MPS) -> Array:
    """Time derivative ``(px', py', theta_deg')`` of ``states`` (..., 3) under yaw rates ``u`` (...) [rad/s].

    ``speed_mps`` is a scalar or broadcasts against ``u`` (a per-aircraft speed). Returns (..., 3)
    in [m/s, m/s, deg/s], the same array type as ``states`` (numpy or torch).
    """
    xp = _xp(states)
    x: Any = states
    th = x[..., 2] * (math.pi / 180.0)  # (...)
    v = speed_mps
    dth = u * (180.0 / math.pi) + 0.0 * th  # (...) broadcast u to the batch
    if xp is np:
        return np.stack([v * np.sin(th), v * np.cos(th), dth], axis=-1)  # type: ignore[return-value]
    return xp.stack([v * xp.sin(th), v * xp.cos(th), dth], dim=-1)  # type: ignore[no-any-return]


def step(states: Array, u: Any, dt: float = DT_S, speed_mps: Any = SPEED_MPS) -> Array:
    """States (..., 3) after ``dt`` seconds of constant yaw rate ``u`` (...) [rad/s], integrated exactly.

    ``speed_mps`` is a scalar or a per-aircraft array (...) [m/s], e.g. for the speed fallback
    that slows flagged aircraft. See the module docstring for the closed form.
    """
    if not dt > 0:
        raise InputError(f"`dt` must be > 0 s; got {dt}.")
    xp = _xp(states)
    x: Any = states
    if xp is np:
        batch = x.shape[:-1]
        for name, value in (("u", u), ("speed_mps", speed_mps)):
            if np.ndim(value) and np.shape(value) != batch:
                raise InputError(
                    f"`{name}` must be a scalar or of shape {batch}; got shape {np.shape(value)}."
                )
    th0 = x[..., 2] * (math.pi / 180.0)  # (...) [rad]
    half = u * dt / 2.0 + 0.0 * th0  # (...) half the heading change [rad]
    # (...) chord length of the arc [m]; numpy's and torch's sinc(a) are sin(pi a) / (pi a)
    chord = speed_mps * dt * xp.sinc(half / math.pi)
    mid = th0 + half  # (...) chord direction
    cols = [
        x[..., 0] + chord * xp.sin(mid),
        x[..., 1] + chord * xp.cos(mid),
        x[..., 2] + half * (360.0 / math.pi),
    ]
    if xp is np:
        return np.stack(cols, axis=-1)  # type: ignore[return-value]
    return xp.stack(cols, dim=-1)  # type: ignore[no-any-return]


def failure_margin(states: Array, half_width_m: float) -> Array:
    """``l(x) = B - |px|`` [m] of states (..., 3): positive on the runway, <= 0 in the failure set."""
    x: Any = states
    return half_width_m - abs(x[..., 0])  # type: ignore[no-any-return]


def failed(states: Array, half_width_m: float) -> Array:
    """Whether states (..., 3) lie in the failure set ``|px| >= B`` (bool (...))."""
    margin: Any = failure_margin(states, half_width_m)
    return margin <= 0  # type: ignore[no-any-return]
