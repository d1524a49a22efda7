"""One recording of a whole study run: tubes and paths in state space, every trajectory set on the runway.

``study_recording(runs/quickstart)`` writes ``study.rrd`` with, per condition, the V = 0 surface of
every tube the run made (the controller's, the safety pipeline's, the retrained controller's) and
the closed-loop paths over them in (px, py, theta); the tubes' slices; and, per trajectory set
(rollouts, the mitigation's VBC and pipelines), the runway view with paths and poses, camera frames
on the "time" timeline (re-rendered at the logged states for a few aircraft, failed ones first),
the estimates, controls, and a pipeline's detector flags and speeds. Entities:

* ``state/<condition>/tube/<tube>``: mesh of V = 0; ``state/<condition>/paths/<set>/<n>``: a path;
* ``slices/<tube>/<condition>``: the value slice at py = 110 m (red: V <= 0);
* ``sets/<set>/...``: what ``log_trajectories`` writes for one set (``world``, ``camera``, ``series``, ``events``);
* ``legend``: this text for the viewer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from airsim.infra.errors import MissingInput
from airsim.infra.outputs import CARD
from reachability.domain import SLICE_PY_M
from tools.rerun_log import blueprints
from tools.rerun_log._recording import FAILED_RGB, SAFE_RGB, TIMELINE, entity_part, image_archetype, recording

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from airsim.loop.rollout import Trajectories
    from reachability import ReachableSet
    from tools.stages.base import RecordedTube

STUDY_RRD = "study.rrd"
UNLISTED_RGB = (128, 128, 128)  # a tube no stage record lists
FRAME_SIZE = (180, 100)


@dataclass
class _Set:
    key: str  # entity part, e.g. rollouts.night-clear
    traj: Trajectories


class _Prefixed:
    """A recording stream that logs every entity under ``root``: one set's loggers, unchanged, in a shared file."""

    def __init__(self, rec: rr.RecordingStream, root: str) -> None:
        self.rec, self.root = rec, root

    def log(self, entity: str, *args: Any, **kwargs: Any) -> None:
        self.rec.log(f"{self.root}/{entity}", *args, **kwargs)

    def send_columns(self, entity: str, *args: Any, **kwargs: Any) -> None:
        self.rec.send_columns(f"{self.root}/{entity}", *args, **kwargs)

    def set_time(self, *args: Any, **kwargs: Any) -> None:
        self.rec.set_time(*args, **kwargs)


def find_sets(run_dir: Path) -> list[_Set]:
    """Every trajectories folder under ``run_dir`` (sorted), keyed by its path with dots."""
    from airsim.loop.rollout import Trajectories

    out = []
    for man in sorted(run_dir.rglob("manifest.json")):
        try:
            schema = json.loads(man.read_text()).get("schema", "")
        except (OSError, json.JSONDecodeError):
            continue
        if str(schema).startswith("trajectories"):
            key = ".".join(man.parent.relative_to(run_dir).parts)
            out.append(_Set(entity_part(key), Trajectories.load(man.parent)))
    return out


def _load_tube(path: Path) -> ReachableSet:
    """A three-state tube, or the speed pipeline's four-state one (its queries answer at the start speed)."""
    from reachability import SpeedTube, Tube

    schema = json.loads((path / CARD).read_text()).get("schema")
    return SpeedTube.load(path) if schema == "speed-tube/1" else Tube.load(path)


def _recorded() -> list[tuple[str, RecordedTube]]:
    """(stage, tube) of every tube a stage record lists (``Stage.tubes``), in run order."""
    from tools.stages import STAGES

    return [(s.name, t) for s in STAGES for t in s.tubes]


def tube_rgb(name: str) -> tuple[int, int, int]:
    """The colour of the recorded tube ``name`` (grey for one no stage lists)."""
    return next((t.rgb for _, t in _recorded() if t.name == name), UNLISTED_RGB)


def find_tubes(run_dir: Path) -> dict[str, Path]:
    """The tubes the run's stages list as artifacts: name -> folder."""
    out = {}
    for stage, tube in _recorded():
        f = run_dir / stage / "stage.json"
        if not f.is_file():
            continue
        rel = json.loads(f.read_text()).get("result", {}).get("artifacts", {}).get(tube.artifact)
        if rel and (run_dir / rel / CARD).is_file():
            out[tube.name] = run_dir / rel
    return out


def _surface_grid(
    tube: ReachableSet, cells: tuple[int, int, int]
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    dom = tube.domain
    axes = (
        np.linspace(-dom.domain_half_width_m, dom.domain_half_width_m, cells[0]),
        np.linspace(*dom.py_range_m, cells[1]),
        np.linspace(*dom.theta_range_deg, cells[2]),
    )
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return mesh, axes


def _log_tubes(
    rec: rr.RecordingStream, tubes: dict[str, ReachableSet], cells: tuple[int, int, int]
) -> list[str]:
    """Surfaces under ``state/<c>/tube/<name>`` and slices under ``slices/<name>/<c>``; returns the slice entities."""
    import rerun as rr

    from tools.rerun_log.surface import surface_from_grid, vertex_normals
    from tools.rerun_log.tubes import value_image

    slice_entities = []
    for c in {c for t in tubes.values() for c in t.table.names}:  # theta up, as on the runway views
        rec.log(f"state/{entity_part(c)}", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for name, tube in tubes.items():
        mesh, axes = _surface_grid(tube, cells)
        for c in tube.table.names:
            values, _ = tube.slice(c, py=SLICE_PY_M)
            entity = f"slices/{entity_part(name)}/{entity_part(c)}"
            rec.log(entity, rr.Image(value_image(values)), static=True)
            slice_entities.append(entity)
            v = tube.value(mesh, c).reshape(cells)
            if not v.min() < 0 < v.max():
                continue
            verts, faces = surface_from_grid(v, axes)
            rec.log(
                f"state/{entity_part(c)}/tube/{entity_part(name)}",
                rr.Mesh3D(
                    vertex_positions=verts,
                    triangle_indices=faces,
                    vertex_normals=vertex_normals(verts, faces) if len(faces) else None,
                    albedo_factor=(*tube_rgb(name), 110),
                    face_rendering="DoubleSided",
                ),
                static=True,
            )
    return slice_entities


def _log_state_paths(rec: rr.RecordingStream, s: _Set) -> None:
    """The set's paths in (px, py, theta) over the tube surfaces of its condition."""
    import rerun as rr

    tr = s.traj
    for n in range(len(tr.failed)):
        ok = np.isfinite(tr.states[n]).all(axis=-1)
        if ok.sum() < 2:
            continue
        rec.log(
            f"state/{entity_part(tr.condition)}/paths/{s.key}/{n}",
            rr.LineStrips3D([tr.states[n, ok]], colors=FAILED_RGB if tr.failed[n] else SAFE_RGB, radii=0.15),
            static=True,
        )


def _log_frames(rec: _Prefixed, s: _Set, cams: list[int], jpeg_quality: int) -> None:
    """Re-render what aircraft ``cams`` saw at each step its policy was asked (the runs keep no frames)."""
    from airsim import Sensor
    from tools.rerun_log import entities as E

    tr = s.traj
    with Sensor(tr.runway, resolution=FRAME_SIZE) as sensor:
        for n in cams:
            asked = np.flatnonzero(np.isfinite(tr.controls[n]) & np.isfinite(tr.states[n]).all(axis=-1))
            if not len(asked):
                continue
            frames = sensor.render_batch(tr.states[n, asked], tr.condition)
            for k, img in zip(asked, frames, strict=True):
                rec.set_time(TIMELINE, duration=float(tr.times[k]))
                rec.log(E.camera(n), image_archetype(img, jpeg_quality))


def _log_set(rec: rr.RecordingStream, s: _Set, frames_per_set: int, jpeg_quality: int) -> list[int]:
    """One set under ``sets/<key>`` with the trajectory loggers; returns the aircraft whose frames are shown."""
    from airsim.world import runways as runway_specs
    from tools.rerun_log import trajectories as T

    tr = s.traj
    sub = _Prefixed(rec, f"sets/{s.key}")
    pos = T.world_xyz(tr.states)
    heading = T.ARROW_M * T.heading_xyz(tr.states[..., 2])
    finite = np.isfinite(tr.states).all(axis=-1)
    T._log_runway(sub, runway_specs.runway(tr.runway))  # type: ignore[arg-type]
    for n in range(len(tr.failed)):
        ok = finite[n]
        if not ok.any():
            continue
        T._log_path_and_pose(sub, tr, n, pos, heading, ok)  # type: ignore[arg-type]
        T._log_state_series(sub, tr, n, ok)  # type: ignore[arg-type]
        T._log_control_series(sub, tr, n)  # type: ignore[arg-type]
        if tr.failed[n]:
            T._log_failure(sub, tr, n, pos, ok)  # type: ignore[arg-type]
    cams = [int(n) for n in np.argsort(~tr.failed, kind="stable")[:frames_per_set]]
    if frames_per_set:
        _log_frames(sub, s, cams, jpeg_quality)
    return cams


def _layout(
    conditions: list[str],
    slice_entities: list[str],
    sets: list[_Set],
    cams: dict[str, list[int]],
    active: str | None = None,
) -> rrb.Blueprint:
    import rerun.blueprint as rrb

    from tools.rerun_log.trajectories import _view_points

    tabs: list[rrb.Container | rrb.View] = []
    for c in conditions:
        part = entity_part(c)
        space = rrb.Spatial3DView(
            origin=f"/state/{part}",
            name=f"{c}: tubes (V = 0) and paths; x = px [m], y = py [m], z = theta [deg]",
            eye_controls=rrb.EyeControls3D(
                position=(0.0, 20.0, 45.0), look_target=(0.0, 170.0, 0.0), eye_up=(0, 0, 1)
            ),
        )
        mine = [e for e in slice_entities if e.endswith(f"/{part}")]
        slices = [rrb.Spatial2DView(origin=f"/{e}", name=e.split("/")[1]) for e in mine]
        tabs.append(rrb.Horizontal(space, rrb.Vertical(*slices), column_shares=[3, 1], name=f"tubes: {c}"))
    for s in sets:
        finite = np.isfinite(s.traj.states).all(axis=-1)
        target, eye = _view_points(s.traj, finite)
        series = ["px", "theta", "u"]
        series += [q for q, v in (("flag", s.traj.flags), ("speed", s.traj.speeds)) if v is not None]
        tabs.append(
            blueprints.trajectories_view(
                cams[s.key], target, eye, root=f"sets/{s.key}", series=series, name=s.key
            )
        )
    tabs.append(rrb.TextDocumentView(origin="/legend", name="legend"))
    names = [getattr(t, "name", None) for t in tabs]
    index = names.index(active) if active in names else 0
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=index), rrb.TimePanel(timeline=TIMELINE), collapse_panels=True
    )


def study_recording(
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    frames_per_set: int = 3,
    jpeg_quality: int = 80,
    cells: tuple[int, int, int] = (61, 9, 61),
    active: str | None = None,
) -> Path:
    """Write one ``.rrd`` of the run at ``run_dir`` (default ``<run>/study.rrd``); returns its path.

    ``active`` names the tab the viewer opens on (``tubes: <condition>`` or a set such as
    ``rollouts.night-clear``); the first tube tab by default."""
    import rerun as rr

    run = Path(run_dir)
    sets, tube_dirs = find_sets(run), find_tubes(run)
    if not sets and not tube_dirs:
        raise MissingInput(
            f"{run} holds no trajectories and no tubes of a study; run `workbench study` first."
        )
    tubes = {name: _load_tube(p) for name, p in tube_dirs.items()}
    conditions = sorted({c for t in tubes.values() for c in t.table.names} | {s.traj.condition for s in sets})
    # the layout needs the camera aircraft before logging: the same rule as _log_set
    cams = {s.key: [int(n) for n in np.argsort(~s.traj.failed, kind="stable")[:frames_per_set]] for s in sets}
    slice_entities = [
        f"slices/{entity_part(name)}/{entity_part(c)}" for name, t in tubes.items() for c in t.table.names
    ]
    layout = _layout(conditions, slice_entities, sets, cams, active)
    dest = Path(out) if out is not None else run / STUDY_RRD
    with recording(dest, "study", layout, f"study {run.name}") as rec:
        _log_tubes(rec, tubes, cells)
        for s in sets:
            _log_state_paths(rec, s)
            _log_set(rec, s, frames_per_set, jpeg_quality)
        legend = (
            (__doc__ or "").strip()
            + "\n\nTubes: "
            + ", ".join(f"{name} ({p.relative_to(run)})" for name, p in tube_dirs.items())
        )
        rec.log("legend", rr.TextDocument(legend, media_type=rr.MediaType.MARKDOWN), static=True)
    return dest
