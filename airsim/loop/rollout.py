"""The closed loop, batched over many aircraft: render, estimate, steer, integrate, until failure or horizon.

At each control step ``t_k = k dt`` (``dt = dynamics.CONTROL_PERIOD_S``) every live aircraft's
camera image is rendered with one ``Sensor`` (``render_batch``), the policy maps the batch to
yaw rates ``u``, and ``dynamics.step`` integrates each aircraft exactly over ``dt``. An
aircraft stops at the first sample where ``|px| >= B`` (the failure set) or at the horizon.

A policy is any callable ``policy(states (n, 3), images (n, H, W, 3) uint8 | None) -> u (n,)``
[rad/s]. If it has ``act(states, images) -> (u, estimates (n, 2))`` the estimates are
recorded too; if its ``needs_images`` is False nothing is rendered for it. A policy that also
sets the speed (e.g. a safety pipeline that slows down on flagged frames) has
``decide(states, images, speed_mps (n,)) -> Action`` instead: it sees each live aircraft's
current speed and returns the yaw rates, optionally the estimates, the speed to hold over the
step and per-aircraft flags; ``Trajectories.speeds`` and ``.flags`` record them per step.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from rich.progress import Progress

from airsim.camera.sensor import Sensor, as_states
from airsim.infra.errors import InputError, MissingInput
from airsim.infra.outputs import claim_output
from airsim.infra.provenance import read_json, write_json_atomic
from airsim.loop import budget as rollout_budget
from airsim.loop import dynamics
from airsim.world import conditions as environment
from airsim.world import runways as runway_specs
from airsim.world.conditions import Condition
from airsim.world.runways import RunwaySpec

Policy = Callable[[Any, Any], np.ndarray]  # (states (N, 3) or None, images (N, H, W, 3) or None) -> u (N,)
SCHEMA = "trajectories/1"
_ARRAYS = ("times", "states", "controls", "estimates", "alive", "failure_time", "failed", "speed_mps")
_OPTIONAL = ("frames", "speeds", "flags")  # saved when present; files without them still load
_FILES = ("arrays.npz", ".*.tmp*")  # what ``save`` writes before its manifest (a killed save leaves them)


@dataclass
class Action:
    """What a ``decide`` policy chose for the n live aircraft at one control step."""

    u: np.ndarray  # (n,) yaw rates [rad/s]
    estimates: np.ndarray | None = None  # (n, 2) (CTE [m], HE [deg]) behind u; None: not recorded
    speed_mps: np.ndarray | None = None  # (n,) speed held over this step [m/s]; None keeps the current
    flags: np.ndarray | None = None  # (n,) bool, e.g. failure-detector flags; None: not recorded


@dataclass
class Trajectories:
    """Closed-loop runs of N aircraft sampled at T = K + 1 times ``t_k = k dt``.

    ``states[n, k]`` is finite up to the aircraft's last sample (its failure sample or the
    horizon) and NaN after it; ``controls``/``estimates[n, k]`` are what the policy chose at
    ``t_k`` (held until ``t_{k+1}``), NaN where it was not asked; ``alive[n, k]`` is True while
    ``|px| < B`` at every sample up to ``k``. ``frames[n, k]`` is the image the policy saw at
    ``t_k`` (zeros where none), kept only on request. ``speed_mps`` is each aircraft's start
    speed; for ``decide`` policies ``speeds[n, k]`` is the speed held over ``[t_k, t_{k+1})``
    (NaN where not asked) and ``flags[n, k]`` the policy's flag at ``t_k`` (False where not
    asked), both None for other policies.
    """

    times: np.ndarray  # (T,) [s]
    states: np.ndarray  # (N, T, 3) (px [m], py [m], theta [deg])
    controls: np.ndarray  # (N, T) u [rad/s]
    estimates: np.ndarray  # (N, T, 2) (CTE [m], HE [deg])
    alive: np.ndarray  # (N, T) bool
    failure_time: np.ndarray  # (N,) [s], inf where the aircraft never failed
    failed: np.ndarray  # (N,) bool
    speed_mps: np.ndarray  # (N,) start speed [m/s]
    runway: str
    condition: str
    dt: float
    frames: np.ndarray | None = None  # (N, T, H, W, 3) uint8
    speeds: np.ndarray | None = None  # (N, T) speed over [t_k, t_{k+1}) [m/s], decide policies only
    flags: np.ndarray | None = None  # (N, T) bool policy flags at t_k, decide policies only
    meta: dict[str, Any] = field(default_factory=dict)  # anything the caller records (policy, seed)

    def __len__(self) -> int:
        return len(self.states)

    @property
    def final_states(self) -> np.ndarray:
        """Each aircraft's last finite state (N, 3)."""
        last = self.last_index
        return self.states[np.arange(len(self)), last]

    @property
    def last_index(self) -> np.ndarray:
        """Index (N,) of each aircraft's last sample."""
        finite = np.isfinite(self.states[..., 0])  # (N, T)
        return finite.shape[1] - 1 - np.argmax(finite[:, ::-1], axis=1)

    # -- storage ----------------------------------------------------------------------------
    def save(self, directory: str | Path, *, overwrite: bool = False) -> Path:
        """Write ``arrays.npz`` and ``manifest.json`` into ``directory``; returns the directory.

        ``directory`` follows the output rule (``airsim.infra.outputs.claim_output``): new, empty, or
        earlier trajectories, which are replaced only with ``overwrite=True``; a dataset, the
        working directory or a folder of other files is refused before anything is written.
        """
        claim_output(directory, SCHEMA.split("/")[0], option="directory", allowed=_FILES, overwrite=overwrite)
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        arrays.update({name: getattr(self, name) for name in _OPTIONAL if getattr(self, name) is not None})
        tmp = d / f".arrays.{os.getpid()}.tmp.npz"
        np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
        os.replace(tmp, d / "arrays.npz")
        manifest = {
            "schema": SCHEMA,
            "runway": self.runway,
            "condition": self.condition,
            "dt": self.dt,
            "n_aircraft": len(self),
            "n_samples": len(self.times),
            "horizon_s": float(self.times[-1]),
            "n_failed": int(self.failed.sum()),
            "arrays": {k: [list(v.shape), str(v.dtype)] for k, v in arrays.items()},
            "meta": self.meta,
        }
        write_json_atomic(d / "manifest.json", manifest)
        return d

    @classmethod
    def load(cls, directory: str | Path) -> Trajectories:
        """Read trajectories written by ``save``."""
        d = Path(directory)
        if not (d / "manifest.json").is_file():
            raise MissingInput(f"`directory` must hold saved trajectories; {d / 'manifest.json'} is missing.")
        manifest = read_json(d / "manifest.json", "trajectories manifest")
        if manifest.get("schema") != SCHEMA:
            raise InputError(
                f"`schema` of {d / 'manifest.json'} must be {SCHEMA!r}; got {manifest.get('schema')!r}."
            )
        with np.load(d / "arrays.npz", allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        names = {f.name for f in fields(cls)}
        return cls(
            **{k: v for k, v in arrays.items() if k in names},
            runway=manifest["runway"],
            condition=manifest["condition"],
            dt=float(manifest["dt"]),
            meta=manifest.get("meta", {}),
        )

    # -- figures ----------------------------------------------------------------------------


def _speeds(speed_mps: float | np.ndarray, n: int) -> np.ndarray:
    v = np.asarray(speed_mps, np.float64)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,) or not (np.isfinite(v) & (v >= 0)).all():
        raise InputError(
            f"`speed_mps` must be a scalar or ({n},) array of finite speeds >= 0; got {speed_mps!r}."
        )
    return v


Decider = Callable[[np.ndarray, Any, np.ndarray], Action]  # (states, images, speeds) -> Action


def as_decider(policy: Any) -> tuple[Decider, bool]:
    """The one protocol the loop calls, ``decide(states, images, speed_mps) -> Action``, for any policy;
    and whether the policy sets speeds itself (so that speeds and flags are recorded).

    A ``decide`` policy is used as it is; an ``act`` policy's (u, estimates) and a plain
    callable's u become an ``Action`` that keeps the speed.
    """
    decide = getattr(policy, "decide", None)
    if decide is not None:
        return decide, True
    act = getattr(policy, "act", None)
    if act is not None:

        def from_act(states: np.ndarray, images: Any, speed_mps: np.ndarray) -> Action:
            u, e = act(states, images)
            return Action(u=u, estimates=e)

        return from_act, False

    def from_call(states: np.ndarray, images: Any, speed_mps: np.ndarray) -> Action:
        return Action(u=policy(states, images))

    return from_call, False


def _yaw_rates(u: Any, n: int) -> np.ndarray:
    """A policy's yaw rates as (n,) float64; a wrong shape or a non-finite value is an error."""
    out = np.asarray(u, np.float64).reshape(-1) if np.ndim(u) else np.full(n, float(u))
    if out.shape != (n,) or not np.isfinite(out).all():
        raise InputError(
            f"`policy` must return {n} finite yaw rates; got shape {out.shape}, "
            f"{int((~np.isfinite(out)).sum())} not finite."
        )
    return out


def _checked_speeds(speed_mps: Any, n: int) -> np.ndarray:
    """A policy's speeds as (n,) float64 >= 0; anything else is an error."""
    v = np.asarray(speed_mps, np.float64)
    if v.shape != (n,) or not (np.isfinite(v) & (v >= 0)).all():
        raise InputError(
            f"`policy` must return {n} finite speeds >= 0 [m/s]; got shape {v.shape}: {v.ravel()[:4].tolist()}..."
        )
    return v


def run(
    policy: Policy,
    runway: str | RunwaySpec,
    condition: str | Condition,
    states: np.ndarray,
    horizon: float = 10.0,
    sensor: Sensor | None = None,
    keep_frames: bool = False,
    *,
    dt: float = dynamics.CONTROL_PERIOD_S,
    speed_mps: float | np.ndarray | None = None,
    resolution: tuple[int, int] | None = None,
    progress: bool = False,
) -> Trajectories:
    """Run ``policy`` in closed loop from ``states`` (N, 3) on ``runway`` under ``condition`` for ``horizon`` s.

    ``sensor`` renders the images (one is built at ``resolution`` and closed afterwards when
    None and the policy needs images); it must show ``runway``. ``speed_mps`` is one start
    speed or one per aircraft [m/s]; None takes the policy's ``speed_mps`` if it has one, else
    ``dynamics.SPEED_MPS``. Only a ``decide`` policy changes the speed during the run.
    """
    spec = runway if isinstance(runway, RunwaySpec) else runway_specs.runway(runway)
    c = environment.condition(condition)
    x0 = as_states(states)
    steps = rollout_budget.horizon_steps(horizon, dt)  # at most MAX_HORIZON_S
    v0 = _speeds(
        getattr(policy, "speed_mps", dynamics.SPEED_MPS) if speed_mps is None else speed_mps, len(x0)
    )
    v = v0.copy()  # (N,) current speed [m/s]
    needs_images = bool(getattr(policy, "needs_images", True))
    decide, records_speed = as_decider(policy)
    if sensor is not None and sensor.scene.runway.name != spec.name:
        raise InputError(
            f"`sensor` must render runway {spec.name}; got a sensor of {sensor.scene.runway.name}."
        )
    own = sensor is None and needs_images
    if own:
        sensor = Sensor(spec, resolution=resolution)
    B = spec.half_width_m
    frame_size = sensor.resolution if keep_frames and needs_images and sensor is not None else None
    try:  # the record is allocated whole: one line naming the limit, not numpy's MemoryError
        rollout_budget.check_record(len(x0), steps, frame_size, records_speed)
    except InputError:
        if own and sensor is not None:
            sensor.close()
        raise
    tr = _empty(x0, v0, steps, dt, frame_size, records_speed, spec.name, environment.name_of(c))
    tr.meta["policy"] = getattr(policy, "__name__", type(policy).__name__)
    tr.alive[:, 0] = ~np.asarray(dynamics.failed(x0, B))
    tr.failure_time[~tr.alive[:, 0]] = 0.0
    try:
        with Progress(disable=not progress, transient=True) as bar:
            task = bar.add_task("rollout", total=steps)
            for k in range(steps):
                idx = np.flatnonzero(tr.alive[:, k])
                if not len(idx):
                    break
                x = tr.states[idx, k]  # (n, 3)
                images = None
                if needs_images:
                    assert sensor is not None
                    images = sensor.render_batch(x, c)  # (n, H, W, 3)
                    if tr.frames is not None:
                        tr.frames[idx, k] = images
                _record(tr, k, idx, decide(x.copy(), images, v[idx].copy()), v)
                nxt = dynamics.step(x, tr.controls[idx, k], dt, v[idx])  # (n, 3)
                tr.states[idx, k + 1] = nxt
                hit = np.asarray(dynamics.failed(nxt, B))
                tr.alive[idx, k + 1] = ~hit
                tr.failure_time[idx[hit]] = tr.times[k + 1]
                bar.advance(task)
    finally:
        if own and sensor is not None:
            sensor.close()
    tr.failed = np.isfinite(tr.failure_time)
    return tr


def _empty(
    x0: np.ndarray,
    v0: np.ndarray,
    steps: int,
    dt: float,
    frame_size: tuple[int, int] | None,
    records_speed: bool,
    runway: str,
    condition: str,
) -> Trajectories:
    """The record of a run before its first step: every sample NaN (or False), the starts in place."""
    n = len(x0)
    tr = Trajectories(
        times=np.arange(steps + 1) * dt,  # (T,)
        states=np.full((n, steps + 1, 3), np.nan),  # (N, T, 3)
        controls=np.full((n, steps + 1), np.nan),  # (N, T)
        estimates=np.full((n, steps + 1, 2), np.nan),  # (N, T, 2)
        alive=np.zeros((n, steps + 1), bool),  # (N, T)
        failure_time=np.full(n, np.inf),  # (N,)
        failed=np.zeros(n, bool),  # (N,), set at the end
        speed_mps=v0,
        runway=runway,
        condition=condition,
        dt=dt,
        frames=None
        if frame_size is None
        else np.zeros((n, steps + 1, frame_size[1], frame_size[0], 3), np.uint8),
        speeds=np.full((n, steps + 1), np.nan) if records_speed else None,  # (N, T)
        flags=np.zeros((n, steps + 1), bool) if records_speed else None,  # (N, T)
        meta={},
    )
    tr.states[:, 0] = x0
    return tr


def _record(tr: Trajectories, k: int, idx: np.ndarray, a: Action, v: np.ndarray) -> None:
    """Write step ``k``'s action for the live aircraft ``idx`` into ``tr``; a new speed goes into ``v`` (N,)."""
    tr.controls[idx, k] = _yaw_rates(a.u, len(idx))
    if a.estimates is not None:
        tr.estimates[idx, k] = a.estimates
    if a.speed_mps is not None:
        v[idx] = _checked_speeds(a.speed_mps, len(idx))
    if tr.flags is not None and a.flags is not None:
        tr.flags[idx, k] = a.flags
    if tr.speeds is not None:
        tr.speeds[idx, k] = v[idx]
