"""The task environment's arguments, checked before it starts: each mistake a one-line ``InputError`` naming the value.

Kept apart from ``airsim.loop.env`` so the environment reads as the task itself.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from airsim.infra.errors import InputError
from airsim.loop import dynamics
from airsim.world.runways import RunwaySpec

ACTIONS = ("yaw_rate", "steering_deg")
Start = Any  # a state (px [m], py [m], theta [deg]) as any 3-sequence or (3,) array


def checked_action(action: Any) -> np.ndarray:
    """``action`` as (1,) float64 if it is one real, finite number; anything else is a one-line ``InputError``."""
    if isinstance(action, str | bytes | dict):
        raise InputError(f"`action` must be one real number; got a {type(action).__name__}: {action!r}.")
    try:
        a = np.asarray(action)
    except (TypeError, ValueError):  # ragged sequences, objects numpy cannot hold
        raise InputError(f"`action` must be one real number; got {action!r}.") from None
    if a.dtype.kind not in "iuf":  # booleans, complex numbers, strings, objects: never converted
        raise InputError(f"`action` must be one real number (float or int); got {a.dtype} {action!r}.")
    if a.shape not in ((), (1,)):
        raise InputError(f"`action` must be one number, shape (1,); got shape {a.shape}: {a.tolist()!r}.")
    a = a.astype(np.float64).reshape(1)
    if not np.isfinite(a).all():
        raise InputError(f"`action` must be one finite number; got {a.tolist()!r}.")
    return a


def horizon_steps(horizon_s: float, dt: float) -> int:
    """Control steps in ``horizon_s``, counted as ``rollout.run`` counts them."""
    if not (horizon_s > 0 and math.isfinite(horizon_s)):
        raise InputError(f"`horizon_s` must be a finite number of seconds > 0; got {horizon_s}.")
    return math.ceil(horizon_s / dt - 1e-9)


def checked_speed(speed_mps: float) -> float:
    """The taxi speed as a float; it must be finite and >= 0 [m/s]."""
    if not (math.isfinite(speed_mps) and speed_mps >= 0):
        raise InputError(f"`speed_mps` must be a finite speed >= 0 [m/s]; got {speed_mps}.")
    return float(speed_mps)


def checked_action_kind(action: str) -> str:
    """``action`` if it names a known action; otherwise an error listing them."""
    if action not in ACTIONS:
        raise InputError(f"`action` must be one of {', '.join(ACTIONS)}; got {action!r}.")
    return action


def checked_start(start: Start, spec: RunwaySpec) -> np.ndarray:
    """``start`` as a (3,) float64 state on the runway (|px| < B, py before its far end); else an error naming it."""
    half_width_m = spec.half_width_m
    try:
        x = np.asarray(start, np.float64)
    except (TypeError, ValueError):
        raise InputError(f"`start` must be (px [m], py [m], theta [deg]); got {start!r}.") from None
    if x.shape != (3,) or not np.isfinite(x).all():
        raise InputError(f"`start` must be 3 finite numbers (px [m], py [m], theta [deg]); got {x.tolist()}.")
    if dynamics.failed(x, half_width_m):
        raise InputError(
            f"`start` must lie on the runway, |px| < B = {half_width_m:g} m; got px = {x[0]:g} m."
        )
    if x[1] >= spec.length_m:
        raise InputError(
            f"`start` must lie before the runway's far end, py < {spec.length_m:g} m; got py = {x[1]:g} m."
        )
    return x
