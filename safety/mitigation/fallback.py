"""The fallbacks a safety pipeline switches to on flagged frames (the paper's two): GPS steering, or slowing down.

Each fallback answers ``respond(states, u, estimates, flags, speed_mps) -> (u, estimates,
speed_mps)``: given the VBC's yaw rates ``u`` (n,) [rad/s] and estimates (n, 2) for the n
aircraft, the detector's ``flags`` (n,) and their current speeds (n,) [m/s], it returns what the
aircraft do over the next control period.

* ``GPSFallback``: on flagged frames steer with the P-controller on a noisy GPS reading,
  ``u = tan(-0.74 px_gps - 0.44 theta_gps)``, ``(px_gps, theta_gps) = (px, theta) + N(0, diag(std^2))``
  (px [m], theta [deg]; the same steering law and clip as ``airsim.taxinet.p_control``).
* ``SpeedFallback``: each flagged frame lowers the speed at ``decel_mps2`` (the paper's
  0.01 m/s per frame at 25 Hz), down to a stop; the speed is kept on safe frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from airsim.infra.errors import InputError
from airsim.loop import dynamics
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


PAPER_FRAME_HZ = 25.0  # the paper's pipeline control rate; its "0.01 m/s per frame" is stated at no rate
DECEL_MPS2 = 0.01 * PAPER_FRAME_HZ  # 0.25 m/s^2: the paper's 0.01 m/s per frame at 25 Hz


class SpeedFallback:
    """Slow flagged aircraft at ``decel_mps2`` down to a stop; keep the VBC's steering.

    The rule is stated per second so that it does not depend on the control rate: a flagged
    frame of ``frame_s`` seconds lowers the speed by ``decel_mps2 * frame_s``,
    ``v_{k+1} = max(v_k - decel_mps2 frame_s, 0)``. The default, 0.25 m/s^2, is the paper's
    0.01 m/s per frame at its pipeline's 25 Hz (``DECEL_MPS2``). A safe frame keeps the speed
    (the paper hands control back to the VBC, it does not speed up again); ``recover=True``
    raises it at the same rate back to ``v0``. Steering stays the VBC's on flagged frames too:
    there is no other estimate of the state to steer by, and at low speed the same yaw rate
    moves the aircraft less. ``v0`` [m/s] is the start speed (a pipeline hands it to
    ``airsim.loop.rollout.run`` as its ``speed_mps``). Its tube has speed as a fourth state
    (``reachability.speed.pipeline``).
    """

    def __init__(
        self,
        decel_mps2: float = DECEL_MPS2,
        v0: float = dynamics.SPEED_MPS,
        recover: bool = False,
        frame_s: float = dynamics.CONTROL_PERIOD_S,
    ) -> None:
        if not (np.isfinite(decel_mps2) and decel_mps2 >= 0):
            raise InputError(f"`decel_mps2` must be a finite deceleration >= 0 [m/s^2]; got {decel_mps2}.")
        if not (np.isfinite(v0) and v0 >= 0):
            raise InputError(f"`v0` must be a finite speed >= 0 [m/s]; got {v0}.")
        if not (np.isfinite(frame_s) and frame_s > 0):
            raise InputError(f"`frame_s` must be a finite frame period > 0 [s]; got {frame_s}.")
        self.decel_mps2 = float(decel_mps2)
        self.v0 = float(v0)
        self.recover = bool(recover)
        self.frame_s = float(frame_s)

    @property
    def decrement_mps(self) -> float:
        """Speed taken off per flagged frame [m/s] (``decel_mps2 * frame_s``)."""
        return self.decel_mps2 * self.frame_s

    def slow(self, speed_mps: np.ndarray, flags: np.ndarray) -> np.ndarray:
        """Speeds (n,) [m/s] after one frame: lowered (not below 0) where flagged; kept (or, with
        ``recover``, raised up to ``v0``) elsewhere."""
        v = np.asarray(speed_mps, np.float64)
        d = self.decrement_mps
        up = np.where(v < self.v0, np.minimum(v + d, self.v0), v) if self.recover else v
        return np.where(_flags(flags, len(v)), np.maximum(v - d, 0.0), up)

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
    "speed": FallbackEntry(
        lambda seed: SpeedFallback(),
        f"-{DECEL_MPS2:g} m/s^2 on flagged frames (0.01 m/s per frame at 25 Hz), down to a stop",
    ),
}


def fallback(name: str, seed: int = 0) -> Fallback:
    """The registered fallback ``name`` (seeded where it draws noise); an unknown name lists the valid ones.

    ``gps`` here and the policy ``gps`` of ``airsim.loop.jobs`` are one law: ``GPSFallback``
    is the ``NoisyStateController`` with ``respond``, so the same seed gives the same controls.
    """
    if name not in FALLBACKS:
        raise InputError(f"`fallback` must be one of {', '.join(FALLBACKS)}; got {name!r}.")
    return FALLBACKS[name].make(seed)
