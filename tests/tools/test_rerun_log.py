"""rerun recordings written from real rollouts, renders and analytic tubes, read back with rerun's own reader."""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
import trimesh

import airsim
from airsim.infra.errors import InputError
from airsim.loop.rollout import Trajectories, run
from airsim.taxinet import TrueStateController
from tools.rerun_log import (
    entities as E,
)
from tools.rerun_log import (
    log_detector,
    log_slices,
    log_trajectories,
    surface_from_grid,
    value_image,
    view,
)

# aircraft 2 starts steering hard toward the right edge and leaves the runway; the others recover
STARTS = np.array([[0.0, 110.0, 0.0], [6.0, 120.0, 20.0], [-8.0, 130.0, -28.0], [3.0, 140.0, 10.0]])


class SeeingTrueState(TrueStateController):
    """The true-state P-controller, asking for images so the rollout renders (and keeps) real frames."""

    needs_images = True


@pytest.fixture(scope="module")
def traj() -> Trajectories:
    return run(TrueStateController(), "KMWH", "morning-clear", STARTS, horizon=3.0)


def read(path: Path) -> dict[str, list[pa.RecordBatch]]:
    """All chunks of the first recording in ``path``, as arrow batches grouped by entity path."""
    out: dict[str, list[pa.RecordBatch]] = defaultdict(list)
    for chunk in rr.chunk.RrdReader(path).stream():
        out[chunk.entity_path].append(chunk.to_record_batch())
    return out


def column(batches: list[pa.RecordBatch], name: str) -> list:  # type: ignore[type-arg]
    """Rows of column ``name`` over the chunks that hold it, in time order where they are timed."""
    rows = []
    for b in batches:
        if name in b.schema.names:
            times = b.column("time").to_pylist() if "time" in b.schema.names else [None] * b.num_rows
            rows += list(zip(times, b.column(name).to_pylist(), strict=True))
    rows.sort(key=lambda r: (r[0] is not None, r[0]))
    return [r[1] for r in rows]


def views(path: Path) -> set[tuple[str, str]]:
    """(kind, origin) of every view in the blueprint stored with the recording, e.g. ("3D", "/world")."""
    reader = rr.chunk.RrdReader(path)
    (blueprint,) = reader.blueprints()
    out = set()
    for chunk in reader.stream(store=blueprint):
        b = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in b.schema.names:
            kinds = b.column("ViewBlueprint:class_identifier").to_pylist()
            origins = b.column("ViewBlueprint:space_origin").to_pylist()
            out |= {(k[0], o[0]) for k, o in zip(kinds, origins, strict=True)}
    return out


def seconds(batches: list[pa.RecordBatch]) -> np.ndarray:
    """The "time" index [s] of the timed rows of an entity."""
    t = [x.total_seconds() for b in batches if "time" in b.schema.names for x in b.column("time").to_pylist()]
    return np.sort(np.asarray(t))


def rgb(packed: int) -> tuple[int, int, int]:
    """rerun's packed 0xRRGGBBAA colour as (r, g, b)."""
    return (packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255


# -- trajectories ----------------------------------------------------------------------------------


def test_trajectory_recording_holds_runway_paths_poses_and_the_time_timeline(
    traj: Trajectories, tmp_path: Path
) -> None:
    assert traj.failed.tolist() == [False, False, True, False]
    path = log_trajectories(traj, "KMWH", tmp_path / "traj.rrd")
    assert path == tmp_path / "traj.rrd" and path.is_file()

    reader = rr.chunk.RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["runway-workbench-trajectories"]
    assert len(reader.blueprints()) == 1  # the layout travels with the recording
    schema = reader.store().schema()
    assert "time" in [c.name for c in schema.index_columns()]
    paths = set(schema.entity_paths())
    for part in ("pavement", "centreline", "edges", "domain"):
        assert f"/{E.RUNWAY}/{part}" in paths

    chunks = read(path)
    finite = np.isfinite(traj.states).all(axis=-1)  # (N, T)
    total = 0
    for n in range(len(traj)):
        ok = finite[n]
        pose = chunks[f"/{E.aircraft(n)}/pose"]
        origins = np.array([o[0] for o in column(pose, "Arrows3D:origins")])  # one arrow per sample
        assert origins.shape == (ok.sum(), 3)
        np.testing.assert_allclose(origins[:, 0], -traj.states[n, ok, 0], atol=1e-4)  # x = -px
        np.testing.assert_allclose(origins[:, 1], traj.states[n, ok, 1], atol=1e-3)  # y = py
        np.testing.assert_allclose(seconds(pose), traj.times[ok], atol=1e-9)
        (strip,) = column(chunks[f"/{E.aircraft(n)}/path"], "LineStrips3D:strips")[0]
        assert len(strip) == ok.sum()
        (colour,) = column(chunks[f"/{E.aircraft(n)}/path"], "LineStrips3D:colors")[0]
        assert rgb(colour) == ((214, 39, 40) if traj.failed[n] else (44, 160, 44))
        px = [s[0] for s in column(chunks[f"/{E.series('px', n, 'true')}"], "Scalars:scalars")]
        np.testing.assert_allclose(px, traj.states[n, ok, 0])
        asked = np.isfinite(traj.controls[n])
        u = [s[0] for s in column(chunks[f"/{E.series('u', n)}"], "Scalars:scalars")]
        np.testing.assert_allclose(u, traj.controls[n, asked])
        est = [s[0] for s in column(chunks[f"/{E.series('theta', n, 'estimate')}"], "Scalars:scalars")]
        np.testing.assert_allclose(est, traj.estimates[n, asked, 1])
        assert (f"/{E.aircraft(n)}/failure" in paths) == bool(traj.failed[n])
        total += len(origins)
    assert total == int(finite.sum())

    (event,) = column(chunks[f"/{E.EVENTS}"], "TextLog:text")
    assert "aircraft 2" in event[0]
    np.testing.assert_allclose(seconds(chunks[f"/{E.aircraft(2)}/failure"]), [traj.failure_time[2]])
    assert not any(p.startswith(f"/{E.CAMERA}") for p in paths)  # nothing rendered, no frames


def test_a_pipelines_flags_and_speeds_land_on_the_timeline(traj: Trajectories, tmp_path: Path) -> None:
    n, t = traj.controls.shape
    flags = np.zeros((n, t), bool)
    flags[:, ::3] = True
    speeds = np.where(flags, 4.0, 5.0)
    piped = dataclasses.replace(traj, flags=flags, speeds=speeds)
    chunks = read(log_trajectories(piped, "KMWH", tmp_path / "p.rrd"))
    for i in range(n):
        asked = np.isfinite(traj.controls[i])
        got = [s[0] for s in column(chunks[f"/{E.series('flag', i)}"], "Scalars:scalars")]
        np.testing.assert_array_equal(got, flags[i, asked].astype(float))
        got = [s[0] for s in column(chunks[f"/{E.series('speed', i)}"], "Scalars:scalars")]
        np.testing.assert_array_equal(got, speeds[i, asked])
    assert not any("flag" in p for p in read(log_trajectories(traj, "KMWH", tmp_path / "q.rrd")))


def test_rendered_frames_land_on_the_time_timeline(sensors: dict[str, airsim.Sensor], tmp_path: Path) -> None:
    sensor = sensors["KMWH"]
    traj = run(
        SeeingTrueState(), "KMWH", "evening-clear", STARTS[:2], horizon=0.5, sensor=sensor, keep_frames=True
    )
    assert traj.frames is not None
    h, w = traj.frames.shape[2:4]
    path = log_trajectories(traj, None, tmp_path / "frames.rrd")
    assert views(path) == {
        ("3D", f"/{E.WORLD}"),
        ("2D", f"/{E.camera(0)}"),
        ("2D", f"/{E.camera(1)}"),
        ("TimeSeries", f"/{E.SERIES}/px"),
        ("TimeSeries", f"/{E.SERIES}/theta"),
        ("TimeSeries", f"/{E.SERIES}/u"),
        ("TextLog", f"/{E.EVENTS}"),
    }
    chunks = read(path)
    for n in range(len(traj)):
        asked = np.isfinite(traj.controls[n])
        cam = chunks[f"/{E.camera(n)}"]
        buffers = column(cam, "Image:buffer")
        assert len(buffers) == asked.sum()
        np.testing.assert_allclose(seconds(cam), traj.times[asked], atol=1e-9)
        first = np.asarray(buffers[0][0], np.uint8).reshape(h, w, 3)
        np.testing.assert_array_equal(first, traj.frames[n, 0])  # lossless by default

    small = log_trajectories(traj, None, tmp_path / "jpeg.rrd", jpeg_quality=80)
    jpegs = column(read(small)[f"/{E.camera(0)}"], "EncodedImage:blob")
    assert len(jpegs) == np.isfinite(traj.controls[0]).sum()
    assert small.stat().st_size < (tmp_path / "frames.rrd").stat().st_size


def test_view_turns_saved_trajectories_into_a_recording_and_prints_how_to_open_it(
    traj: Trajectories, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = traj.save(tmp_path / "run")
    rrd = view(folder)
    assert rrd == folder / "trajectories.rrd" and rrd.is_file()
    assert str(rrd) in capsys.readouterr().out
    assert rr.chunk.RrdReader(rrd).store().schema().entity_paths()  # a readable recording

    assert view(rrd) == rrd  # an .rrd is returned as it is
    copied = view(rrd, out=tmp_path / "copy.rrd")
    assert copied.read_bytes() == rrd.read_bytes()

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert view(rrd, spawn=True) == rrd  # no display: the command is printed, nothing spawned
    assert "no display" in capsys.readouterr().out

    with pytest.raises(FileNotFoundError, match=r"Trajectories\.save"):
        view(tmp_path / "nothing-here")


def test_bad_inputs_name_the_argument(traj: Trajectories, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"`out_path` must end in \.rrd"):
        log_trajectories(traj, None, tmp_path / "traj.txt")
    with pytest.raises(ValueError, match="`frames` must be"):
        log_trajectories(traj, None, tmp_path / "t.rrd", frames=np.zeros((1, 2, 4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="`extent` must be"):
        log_slices({"morning-clear": np.zeros((3, 3))}, (1, 0, -30, 30), tmp_path / "s.rrd")
    with pytest.raises(ValueError, match="`slices` must hold"):
        log_slices({}, (-15, 15, -30, 30), tmp_path / "s.rrd")
    with pytest.raises(ValueError, match="`flags` must have"):
        log_detector(np.zeros((2, 4, 4, 3), np.uint8), np.zeros(2), np.zeros(3, bool), tmp_path / "d.rrd")


# -- tubes -----------------------------------------------------------------------------------------

PX = np.linspace(-15.0, 15.0, 41)  # [m]
PY = np.linspace(100.0, 250.0, 7)  # [m]
THETA = np.linspace(-30.0, 30.0, 25)  # [deg]


def tube_value(px: np.ndarray, theta: np.ndarray, lean_m_per_deg: float) -> np.ndarray:
    """An analytic tube: unsafe (V <= 0) where the heading-shifted cross-track error reaches B = 10 m."""
    return 10.0 - np.abs(px + lean_m_per_deg * theta)


def test_slices_recording_has_one_image_per_condition_red_where_unsafe(tmp_path: Path) -> None:
    leans = {"morning-clear": 0.1, "night-overcast": 0.3, "evening-clear": 0.2}
    th, px = np.meshgrid(THETA, PX, indexing="ij")  # (n_theta, n_px)
    slices = {c: tube_value(px, th, k) for c, k in leans.items()}
    P, _, T = np.meshgrid(PX, PY, THETA, indexing="ij")
    mesh = surface_from_grid(tube_value(P, T, 0.3), (PX, PY, THETA))
    path = log_slices(slices, (-15, 15, -30, 30), tmp_path / "tube.rrd", surface=mesh, py_m=150.0)

    assert views(path) >= {("2D", f"/{E.SLICES}/{c}") for c in slices} | {("3D", f"/{E.SURFACE}")}
    chunks = read(path)
    for cond, values in slices.items():
        (fmt,) = column(chunks[f"/{E.SLICES}/{cond}"], "Image:format")
        assert (fmt[0]["height"], fmt[0]["width"]) == (len(THETA), len(PX))
        (buf,) = column(chunks[f"/{E.SLICES}/{cond}"], "Image:buffer")
        img = np.asarray(buf[0], np.uint8).reshape(len(THETA), len(PX), 3)
        red = img[..., 0].astype(int) > img[..., 1].astype(int)  # (n_theta, n_px), row 0 = largest theta
        np.testing.assert_array_equal(red, (values <= 0)[::-1])
    (verts,) = column(chunks[f"/{E.SURFACE}"], "Mesh3D:vertex_positions")
    assert len(verts) == len(mesh[0])
    assert f"/{E.LEGEND}" in chunks


def test_value_image_shades_by_magnitude_and_flips_theta_upward() -> None:
    v = np.array([[-2.0, -1.0, 1.0, 2.0], [0.0, 0.0, 0.0, 0.0]])  # theta_0 row, theta_1 row
    img = value_image(v)
    assert img.shape == (2, 4, 3)
    assert (img[0] == img[0, 0]).all()  # the top row is the largest theta: all V = 0 (unsafe)
    bottom = img[1].astype(int)
    assert bottom[0, 1] < bottom[1, 1] and bottom[3, 1] < bottom[2, 1]  # deeper shade for larger |V|


def test_sphere_surface_is_closed_outward_and_on_the_sphere() -> None:
    axes = (np.linspace(-2, 2, 31), np.linspace(-2, 2, 25), np.linspace(-2, 2, 37))
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    r = 1.3
    verts, faces = surface_from_grid(np.sqrt(X**2 + Y**2 + Z**2) - r, axes)
    radius = np.linalg.norm(verts, axis=1)
    assert np.abs(radius - r).max() < 0.01  # chords of a 0.13-0.17 grid cut a sphere of radius 1.3
    mesh = trimesh.Trimesh(verts, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.01)  # positive: normals point out


def test_tube_surface_lies_on_the_boundary_with_normals_toward_safety() -> None:
    P, _, T = np.meshgrid(PX, PY, THETA, indexing="ij")
    verts, faces = surface_from_grid(tube_value(P, T, 0.3), (PX, PY, THETA))
    s = verts[:, 0] + 0.3 * verts[:, 2]
    np.testing.assert_allclose(np.abs(s), 10.0, atol=1e-9)  # V is linear in each cell: exact crossings
    p = verts[faces]  # (F, 3, 3)
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area = np.linalg.norm(normal, axis=1)
    centre = p.mean(axis=1)
    toward_safe = -np.sign(centre[:, 0] + 0.3 * centre[:, 2])[:, None] * np.array([1.0, 0.0, 0.3])
    assert ((normal * toward_safe).sum(axis=1) > 0)[area > 1e-9].all()


def test_surface_from_grid_rejects_bad_grids() -> None:
    with pytest.raises(ValueError, match="`values` must be a 3D grid"):
        surface_from_grid(np.zeros((3, 3)), (PX, PY))
    with pytest.raises(ValueError, match=r"`axes\[1\]` must be 3 increasing"):
        surface_from_grid(np.zeros((3, 3, 3)), (np.arange(3.0), np.zeros(3), np.arange(3.0)))
    v, f = surface_from_grid(np.ones((3, 3, 3)), (np.arange(3.0),) * 3)  # no crossing: empty mesh
    assert v.shape == (0, 3) and f.shape == (0, 3)


# -- failure detector ------------------------------------------------------------------------------


def test_detector_recording_has_scores_flags_and_frames(
    sensors: dict[str, airsim.Sensor], tmp_path: Path
) -> None:
    states = np.stack([np.linspace(0, 9, 6), np.linspace(110, 135, 6), np.zeros(6)], -1)  # drifting left
    images = sensors["KMWH"].render_batch(states, "night-overcast")  # (6, H, W, 3)
    scores = np.array([0.1, 0.7, 0.3, 0.8, 0.9, 0.2])
    threshold = 0.6
    flags = scores >= threshold
    times = np.arange(6) * 0.1
    path = log_detector(images, scores, flags, tmp_path / "fd.rrd", times_s=times, threshold=threshold)

    assert views(path) == {
        ("2D", f"/{E.DETECTOR_CAMERA}"),
        ("TimeSeries", f"/{E.DETECTOR}/score"),
        ("TimeSeries", f"/{E.DETECTOR_FLAG}"),
    }
    reader = rr.chunk.RrdReader(path)
    assert "time" in [c.name for c in reader.store().schema().index_columns()]
    chunks = read(path)
    np.testing.assert_allclose(
        [s[0] for s in column(chunks[f"/{E.DETECTOR_SCORE}"], "Scalars:scalars")], scores
    )
    np.testing.assert_allclose(seconds(chunks[f"/{E.DETECTOR_SCORE}"]), times, atol=1e-9)
    logged_flags = [s[0] for s in column(chunks[f"/{E.DETECTOR_FLAG}"], "Scalars:scalars")]
    np.testing.assert_array_equal(logged_flags, flags.astype(float))
    assert column(chunks[f"/{E.DETECTOR_THRESHOLD}"], "Scalars:scalars") == [[threshold]] * 6
    assert len(column(chunks[f"/{E.DETECTOR_CAMERA}"], "Image:buffer")) == 6
    frame = chunks[f"/{E.DETECTOR_CAMERA}/flag"]  # a red frame while flagged, cleared after
    assert len(column(frame, "Boxes2D:half_sizes")) == flags.sum()
    assert len(column(frame, "Clear:is_recursive")) == 2  # flagged -> safe at frames 2 and 5

    untimed = log_detector(images, scores, flags, tmp_path / "fd-frames.rrd")
    index = [c.name for c in rr.chunk.RrdReader(untimed).store().schema().index_columns()]
    assert "frame" in index and "time" not in index


def test_a_day_sweep_lands_on_the_sun_hour_timeline_one_image_an_hour(tmp_path: Path) -> None:
    th, px = np.meshgrid(THETA, PX, indexing="ij")
    hours = [17.0, 18.25, 19.5]
    day = {"cloud=0": [(h, tube_value(px, th, 0.1 * k)) for k, h in enumerate(hours)]}
    path = log_slices(
        {"morning-clear": tube_value(px, th, 0.1)}, (-15, 15, -30, 30), tmp_path / "d.rrd", day=day
    )
    entity = f"/{E.DAY}/cloud\\=0"
    assert ("2D", entity) in views(path)
    batches = read(path)[entity]
    logged = sorted(x.total_seconds() / 3600 for b in batches for x in b.column("sun_hour").to_pylist())
    assert logged == hours
    with pytest.raises(InputError, match=r"hours rising in \[0, 24\)") as err:
        log_slices(
            {"a": tube_value(px, th, 0.1)}, (-15, 15, -30, 30), tmp_path / "e.rrd", day={"c": [(25.0, px)]}
        )
    assert "\n" not in str(err.value) and not (tmp_path / "e.rrd").exists()


def test_a_continuous_tubes_day_sweep_spans_its_box_at_both_cloud_ends() -> None:
    import torch

    from reachability import ConditionTable, Domain, Tube
    from reachability.condition_design import ConditionRange
    from reachability.value_net import Architecture, Normalisation, ValueNet
    from tools.rerun_log.tube_folder import day_sweep

    r = ConditionRange((17.0, 19.0), (0.0, 1.0), 4)
    domain = Domain.of_runway("KMWH")
    torch.manual_seed(0)
    net = ValueNet(
        Architecture(hidden=8, layers=2), Normalisation.of(domain, ConditionTable.of(r.names()), r.box)
    )
    tube = Tube(net, domain, ConditionTable.of(r.names()), {"condition_range": [list(b) for b in r.box]})
    sweep = day_sweep(tube, py=110.0, step_h=0.5)
    assert list(sweep) == ["cloud=0", "cloud=1"]
    assert [h for h, _ in sweep["cloud=0"]] == [17.0, 17.5, 18.0, 18.5, 19.0]
    np.testing.assert_array_equal(sweep["cloud=1"][2][1], tube.slice("hour=18,cloud=1", py=110.0)[0])
