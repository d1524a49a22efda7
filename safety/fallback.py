"""The fallbacks a safety pipeline switches to on flagged frames (the paper's two): GPS steering, or slowing down.

Each fallback answers ``respond(states, u, estimates, flags, speed_mps) -> (u, estimates,
speed_mps)``: given the VBC's yaw rates ``u`` (n,) [rad/s] and estimates (n, 2) for the n
aircraft, the detector's ``flags`` (n,) and their current speeds (n,) [m/s], it returns what the
aircraft do over the next control period.

* ``GPSFallback``: on flagged frames steer with the P-controller on a noisy GPS reading,
  ``u = tan(-0.74 px_gps - 0.44 theta_gps)``, ``(px_gps, theta_gps) = (px, theta) + N(0, diag(std^2))``
  (px [m], theta [deg]; the same steering law and clip as ``airsim.taxinet.p_control``).
* ``SpeedFallback``: each flagged frame lowers the speed by ``decrement_mps``, down to a stop
  (``v = max(v - decrement, 0)``); the speed is kept on safe frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from airsim import dynamics
from airsim.errors import InputError
from airsim.taxinet.controller import NoisyStateController


class Fallback(Protocol):
    """What a safety pipeline asks a fallback: the controls and speeds of the aircraft, given the flags."""

    def respond(
        self,
        states: np.ndarray,
        u: np.ndarray,
        estimates: np.ndarray,
        flags: np.ndarray,
        speed_mps: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u (n,) [rad/s], estimates (n, 2), speed_mps (n,))`` for the next control period."""
        ...


class GPSFallback(NoisyStateController):
    """Steer flagged aircraft with the P-controller on GPS: the true ``(px, theta)`` plus ``N(0, diag(std^2))``.

    It is the ``NoisyStateController`` (a state policy on its own, ``needs_images`` False) with
    ``respond``. The noise comes from one generator seeded with ``seed``: one (2,) draw per
    aircraft per call, in batch order, for every aircraft (flagged or not), so an aircraft's
    noise does not depend on which others were flagged, and the same seed and sequence of
    calls give the same controls.
    """

    def __init__(self, std: Sequence[float] = (1.0, 1.0), seed: int = 0) -> None:
        super().__init__(std, seed)
        self.seed = int(seed)

    def respond(
        self,
        states: np.ndarray,
        u: np.ndarray,
        estimates: np.ndarray,
        flags: np.ndarray,
        speed_mps: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The GPS controls and readings on flagged rows, the VBC's elsewhere; speeds unchanged."""
        f = _flags(flags, len(u))
        u_gps, est_gps = self.act(states)  # (n,), (n, 2)
        u_out = np.where(f, u_gps, np.asarray(u, np.float64))
        est_out = np.where(f[:, None], est_gps, np.asarray(estimates, np.float64))
        return u_out, est_out, np.asarray(speed_mps, np.float64)


class SpeedFallback:
    """Slow flagged aircraft by ``decrement_mps`` per flagged frame, down to a stop; keep the VBC's steering.

    ``v_{k+1} = max(v_k - decrement_mps, 0)`` on a flagged frame and
    ``v_{k+1} = min(v_k + recover_mps, v0)`` on a safe one: the aircraft resumes at the rate it
    slowed (``recover_mps = decrement_mps`` unless given; 0 never restores the speed). Steering stays the VBC's
    on flagged frames too: there is no other estimate of the state to steer by, and at low
    speed the same yaw rate moves the aircraft less. ``v0`` [m/s] is the start speed (a
    pipeline hands it to ``airsim.rollout.run`` as its ``speed_mps``). Speed is a fourth state,
    so this fallback is evaluated by rollouts, not by the 3-D tubes.
    """

    def __init__(
        self, decrement_mps: float = 0.01, v0: float = dynamics.SPEED_MPS, recover_mps: float | None = None
    ) -> None:
        if not (np.isfinite(decrement_mps) and decrement_mps >= 0):
            raise InputError(f"`decrement_mps` must be a finite speed >= 0 [m/s]; got {decrement_mps}.")
        recover = decrement_mps if recover_mps is None else recover_mps
        if not (np.isfinite(recover) and recover >= 0):
            raise InputError(f"`recover_mps` must be a finite speed >= 0 [m/s]; got {recover_mps}.")
        self.recover_mps = float(recover)
        if not (np.isfinite(v0) and v0 >= 0):
            raise InputError(f"`v0` must be a finite speed >= 0 [m/s]; got {v0}.")
        self.decrement_mps = float(decrement_mps)
        self.v0 = float(v0)

    def slow(self, speed_mps: np.ndarray, flags: np.ndarray) -> np.ndarray:
        """Speeds (n,) [m/s] after one frame: lowered (not below 0) where flagged, raised (not above v0) elsewhere."""
        v = np.asarray(speed_mps, np.float64)
        up = np.where(v < self.v0, np.minimum(v + self.recover_mps, self.v0), v)
        return np.where(_flags(flags, len(v)), np.maximum(v - self.decrement_mps, 0.0), up)

    def respond(
        self,
        states: np.ndarray,
        u: np.ndarray,
        estimates: np.ndarray,
        flags: np.ndarray,
        speed_mps: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The VBC's controls and estimates; speeds lowered where flagged."""
        return np.asarray(u, np.float64), np.asarray(estimates, np.float64), self.slow(speed_mps, flags)


def _flags(flags: np.ndarray, n: int) -> np.ndarray:
    f = np.asarray(flags)
    if f.shape != (n,) or f.dtype != bool:
        raise InputError(
            f"`flags` must be ({n},) bool, one per aircraft; got shape {f.shape}, dtype {f.dtype}."
        )
    return f


@dataclass(frozen=True)
class FallbackEntry:
    """A registered fallback: how to make it from a seed, and what it does (for listings and errors)."""

    make: Callable[[int], Fallback]
    doc: str


FALLBACKS: dict[str, FallbackEntry] = {
    "gps": FallbackEntry(lambda seed: GPSFallback(seed=seed), "P-controller on GPS: (px, theta) + N(0, I)"),
    "speed": FallbackEntry(lambda seed: SpeedFallback(), "-0.01 m/s per flagged frame, down to a stop"),
}


def fallback(name: str, seed: int = 0) -> Fallback:
    """The registered fallback ``name`` (seeded where it draws noise); an unknown name lists the valid ones.

    ``gps`` here and the policy ``gps`` of ``airsim.rollout_jobs`` are one law: ``GPSFallback``
    is the ``NoisyStateController`` with ``respond``, so the same seed gives the same controls.
    """
    if name not in FALLBACKS:
        raise InputError(f"`fallback` must be one of {', '.join(FALLBACKS)}; got {name!r}.")
    return FALLBACKS[name].make(seed)
