"""Closed-loop trajectories on the runway as a recording: 3D paths and poses, camera frames, series, failures."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from airsim.infra.errors import InputError
from tools.rerun_log import blueprints
from tools.rerun_log import entities as E
from tools.rerun_log._recording import (
    FAILED_RGB,
    SAFE_RGB,
    TIMELINE,
    check_jpeg_quality,
    image_archetype,
    recording,
)

if TYPE_CHECKING:
    import rerun as rr

    from airsim.loop.rollout import Trajectories
    from airsim.world.runways import RunwaySpec

AIRCRAFT_Z_M = 0.5  # height of paths and poses above the pavement, so they never hide in it
ARROW_M = 5.0  # pose arrow length: the wheelbase
PAVEMENT_RGB = (140, 140, 136)
EDGE_RGB = (250, 250, 250)
DOMAIN_RGB = (230, 190, 40)


def world_xyz(states: np.ndarray, z_m: float = AIRCRAFT_Z_M) -> np.ndarray:
    """World positions (..., 3) of states (..., 3): x = -px (right, looking down-track), y = py, z up [m]."""
    px, py = states[..., 0], states[..., 1]
    return np.stack([-px, py, np.full_like(px, z_m)], axis=-1)


def heading_xyz(theta_deg: np.ndarray) -> np.ndarray:
    """Unit heading vectors (..., 3) in the world frame: (px', py') = v (sin theta, cos theta), x = -px."""
    th = np.deg2rad(theta_deg)
    return np.stack([-np.sin(th), np.cos(th), np.zeros_like(th)], axis=-1)


def _log_runway(rec: rr.RecordingStream, spec: RunwaySpec) -> None:
    """Pavement over [0, L] down-track and |px| <= B, dashed centreline, edges (|px| = B) and domain (|px| = X)."""
    import rerun as rr

    B, X, L = spec.half_width_m, spec.domain_half_width_m, spec.length_m
    rec.log(E.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        f"{E.RUNWAY}/pavement",
        rr.Mesh3D(
            vertex_positions=[[-B, 0, 0], [B, 0, 0], [B, L, 0], [-B, L, 0]],
            triangle_indices=[[0, 1, 2], [0, 2, 3]],
            vertex_normals=[[0, 0, 1]] * 4,
            albedo_factor=PAVEMENT_RGB,
        ),
        static=True,
    )
    m = spec.markings
    y0 = np.arange(0.0, L, m.centreline_stripe_m + m.centreline_gap_m)  # stripe starts (S,)
    y1 = np.minimum(y0 + m.centreline_stripe_m, L)
    z = 0.02
    dashes = np.stack([np.stack([0 * y0, y0, 0 * y0 + z], -1), np.stack([0 * y1, y1, 0 * y1 + z], -1)], 1)
    rec.log(f"{E.RUNWAY}/centreline", rr.LineStrips3D(dashes, colors=EDGE_RGB, radii=0.3), static=True)
    for name, half, rgb, label in (
        ("edges", B, EDGE_RGB, f"|px| = B = {B:g} m (failure)"),
        ("domain", X, DOMAIN_RGB, f"|px| = X = {X:g} m (domain)"),
    ):
        strips = [[[s * half, 0, z], [s * half, L, z]] for s in (-1, 1)]
        rec.log(
            f"{E.RUNWAY}/{name}",
            rr.LineStrips3D(strips, colors=rgb, radii=0.2, labels=[label, label]),
            static=True,
        )


def _check_frames(frames: np.ndarray, n: int, t: int) -> np.ndarray:
    frames = np.asarray(frames)
    if frames.ndim != 5 or frames.shape[:2] != (n, t) or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise InputError(
            f"`frames` must be a ({n}, {t}, H, W, 3) uint8 array; got {frames.shape} {frames.dtype}."
        )
    return frames


def _camera_order(traj: Trajectories) -> list[int]:
    """Aircraft whose cameras the layout shows: failed ones first, at most ``MAX_CAMERA_TABS``."""
    order = np.argsort(~traj.failed, kind="stable")
    return [int(n) for n in order[: blueprints.MAX_CAMERA_TABS]]


def _resolve_spec(runway_spec: RunwaySpec | str | None, traj: Trajectories) -> RunwaySpec:
    """The runway to draw: ``runway_spec`` itself, or the registered one it (or else ``traj.runway``) names."""
    if runway_spec is None or isinstance(runway_spec, str):
        from airsim.world import runways as runway_specs

        return runway_specs.runway(runway_spec or traj.runway)
    return runway_spec


def _view_points(
    traj: Trajectories, finite: np.ndarray
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(target, eye) of the 3D view [m]: behind and above the finite states (``finite`` (N, T)), else a default."""
    if finite.any():
        ys = traj.states[..., 1][finite]
        target = (0.0, float(ys.mean()), 0.0)
        eye = (0.0, float(ys.min()) - 40.0, 35.0)
    else:
        target, eye = (0.0, 175.0, 0.0), (0.0, 60.0, 60.0)
    return target, eye


def _log_path_and_pose(
    rec: rr.RecordingStream, traj: Trajectories, n: int, pos: np.ndarray, heading: np.ndarray, ok: np.ndarray
) -> None:
    """Aircraft ``n``'s static path and its pose arrows over time, at its finite steps ``ok`` (T,)."""
    import rerun as rr

    rgb = FAILED_RGB if traj.failed[n] else SAFE_RGB
    t = traj.times[ok]
    m = int(ok.sum())
    rec.log(
        f"{E.aircraft(n)}/path",
        rr.LineStrips3D([pos[n, ok]], colors=rgb, radii=0.15, labels=[str(n)]),
        static=True,
    )
    rec.send_columns(
        f"{E.aircraft(n)}/pose",
        indexes=[rr.TimeColumn(TIMELINE, duration=t)],
        columns=rr.Arrows3D.columns(
            origins=pos[n, ok],
            vectors=heading[n, ok],
            colors=np.tile(rgb, (m, 1)),
            radii=np.full(m, 0.4),
        ),
    )


def _log_state_series(rec: rr.RecordingStream, traj: Trajectories, n: int, ok: np.ndarray) -> None:
    """Aircraft ``n``'s true px [m] and theta [deg] at its finite steps ``ok`` (T,), and its estimates where made."""
    import rerun as rr

    rgb = FAILED_RGB if traj.failed[n] else SAFE_RGB
    t = traj.times[ok]
    for q, col in (("px", 0), ("theta", 1)):
        true_entity, est_entity = E.series(q, n, "true"), E.series(q, n, "estimate")
        rec.log(true_entity, rr.SeriesLines(colors=rgb, names=f"{n} true"), static=True)
        rec.send_columns(
            true_entity,
            indexes=[rr.TimeColumn(TIMELINE, duration=t)],
            columns=rr.Scalars.columns(scalars=traj.states[n, ok, 0 if q == "px" else 2]),
        )
        est = traj.estimates[n, :, col]  # (T,)
        has = np.isfinite(est)
        if has.any():
            rec.log(
                est_entity,
                rr.SeriesPoints(colors=rgb, names=f"{n} estimate", markers="cross", marker_sizes=2.0),
                static=True,
            )
            rec.send_columns(
                est_entity,
                indexes=[rr.TimeColumn(TIMELINE, duration=traj.times[has])],
                columns=rr.Scalars.columns(scalars=est[has]),
            )


def _log_control_series(rec: rr.RecordingStream, traj: Trajectories, n: int) -> None:
    """Aircraft ``n``'s control u [rad/s], and a safety pipeline's flags and speeds, where the policy was asked."""
    import rerun as rr

    rgb = FAILED_RGB if traj.failed[n] else SAFE_RGB
    asked = np.isfinite(traj.controls[n])  # (T,): the policy chose u (and saw a frame) here
    if asked.any():
        rec.log(
            E.series("u", n),
            rr.SeriesLines(colors=rgb, names=f"{n} u", interpolation_mode="stepafter"),
            static=True,
        )
        rec.send_columns(
            E.series("u", n),
            indexes=[rr.TimeColumn(TIMELINE, duration=traj.times[asked])],
            columns=rr.Scalars.columns(scalars=traj.controls[n, asked]),
        )
    for quantity, values in (("flag", traj.flags), ("speed", traj.speeds)):
        if values is None or not asked.any():  # a safety pipeline's flags and speeds, when recorded
            continue
        rec.log(
            E.series(quantity, n),
            rr.SeriesLines(colors=rgb, names=f"{n} {quantity}", interpolation_mode="stepafter"),
            static=True,
        )
        rec.send_columns(
            E.series(quantity, n),
            indexes=[rr.TimeColumn(TIMELINE, duration=traj.times[asked])],
            columns=rr.Scalars.columns(scalars=np.asarray(values[n, asked], np.float64)),
        )


def _log_failure(
    rec: rr.RecordingStream, traj: Trajectories, n: int, pos: np.ndarray, ok: np.ndarray
) -> None:
    """Where and when the failed aircraft ``n`` left the runway: a point at its last finite step, and a warning."""
    import rerun as rr

    k = int(np.flatnonzero(ok)[-1])
    rec.set_time(TIMELINE, duration=float(traj.failure_time[n]))
    rec.log(
        f"{E.aircraft(n)}/failure",
        rr.Points3D(pos[n, k], colors=FAILED_RGB, radii=1.0, labels=f"{n} failed"),
    )
    px, py, th = traj.states[n, k]
    rec.log(
        E.EVENTS,
        rr.TextLog(
            f"aircraft {n} left the runway at t = {traj.failure_time[n]:.2f} s: "
            f"px = {px:+.2f} m, py = {py:.1f} m, theta = {th:+.1f} deg",
            level="WARN",
        ),
    )


def _log_frames(
    rec: rr.RecordingStream, traj: Trajectories, shown: np.ndarray, jpeg_quality: int | None
) -> None:
    """The camera frames ``shown`` (N, T, H, W, 3), at the steps where each aircraft's policy was asked."""
    for k, t_s in enumerate(traj.times):
        seen = np.flatnonzero(np.isfinite(traj.controls[:, k]))
        if not len(seen):
            continue
        rec.set_time(TIMELINE, duration=float(t_s))
        for i in seen:
            rec.log(E.camera(int(i)), image_archetype(shown[i, k], jpeg_quality))


def log_trajectories(
    traj: Trajectories,
    runway_spec: RunwaySpec | str | None,
    out_path: str | Path,
    *,
    frames: np.ndarray | None = None,
    jpeg_quality: int | None = None,
) -> Path:
    """Write ``traj`` on its runway to the ``.rrd`` at ``out_path``, with a layout; returns the path.

    Logged: the runway (``runway_spec``, by default ``traj.runway``), each aircraft's path (red if it
    failed, green if not) and its pose on the "time" timeline [s], its camera frames (``frames``
    (N, T, H, W, 3) or ``traj.frames``, where the policy was asked), the true and estimated px [m]
    and theta [deg], the control u [rad/s], and the failures. ``jpeg_quality`` stores frames as JPEG.
    """
    spec = _resolve_spec(runway_spec, traj)
    check_jpeg_quality(jpeg_quality)
    n_air, n_t = traj.states.shape[:2]
    shown = traj.frames if frames is None else frames
    shown = None if shown is None else _check_frames(shown, n_air, n_t)
    pos = world_xyz(traj.states)  # (N, T, 3)
    heading = ARROW_M * heading_xyz(traj.states[..., 2])  # (N, T, 3)
    finite = np.isfinite(traj.states).all(axis=-1)  # (N, T)
    target, eye = _view_points(traj, finite)
    layout = blueprints.trajectories(_camera_order(traj) if shown is not None else [], target, eye)
    name = f"{traj.runway} {traj.condition}: {int(traj.failed.sum())}/{n_air} failed"

    with recording(out_path, "trajectories", layout, name) as rec:
        _log_runway(rec, spec)
        for n in range(n_air):
            ok = finite[n]  # (T,)
            _log_path_and_pose(rec, traj, n, pos, heading, ok)
            _log_state_series(rec, traj, n, ok)
            _log_control_series(rec, traj, n)
            if traj.failed[n]:
                _log_failure(rec, traj, n, pos, ok)
        if shown is not None:
            _log_frames(rec, traj, shown, jpeg_quality)
    return Path(out_path)
