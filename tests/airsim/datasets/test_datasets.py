"""Datasets: resumable renders that equal uninterrupted ones, executors, the reader, and bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import airsim
from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
from airsim.datasets.integrity import check
from airsim.datasets.writer import DatasetMismatch
from airsim.infra.executors import WorkerDied
from airsim.infra.outputs import OutputRefused

ROOT = Path(__file__).resolve().parents[3]
TINY = DatasetConfig(
    runways=("KMWH", "KSFO"),
    conditions=("morning-clear", "night-overcast"),
    states=StatesSpec(n=20),
    resolution=(48, 27),
    unit_size=8,
    seed=3,
)


def _arrays(path: Path) -> dict[str, np.ndarray]:
    d = Dataset(path)
    return {
        "images": np.asarray(d.images[:]),
        "state": d.state,
        "condition": d.condition,
        "runway_index": d.runway_index,
        "condition_index": d.condition_index,
    }


def _assert_same(a: Path, b: Path) -> None:
    x, y = _arrays(a), _arrays(b)
    for k in x:
        assert np.array_equal(x[k], y[k]), k
    ma, mb = (json.loads((p / "manifest.json").read_text()) for p in (a, b))
    assert ma["digest"] == mb["digest"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    render_dataset(TINY, out, workers=0, progress=False)
    return out


def test_rows_hold_every_runway_condition_and_state_in_order(reference: Path) -> None:
    d = Dataset(reference)
    assert len(d) == 2 * 2 * 20 and d.images.shape[1:] == (27, 48, 3)
    assert d.runways == ["KMWH", "KSFO"] and d.conditions == ["morning-clear", "night-overcast"]
    assert np.array_equal(d.runway_index, np.repeat([0, 1], 40))
    assert np.array_equal(d.condition_index, np.tile(np.repeat([0, 1], 20), 2))
    # every condition of a runway sees the same states, inside that runway's domain
    assert np.array_equal(d.state[:20], d.state[20:40])
    for r, name in enumerate(d.runways):
        X = airsim.runway(name).domain_half_width_m
        s = d.state[d.runway_index == r]
        assert np.abs(s[:, 0]).max() <= X and s[:, 1].min() >= 100 and s[:, 1].max() <= 250
    assert np.allclose(d.condition[d.condition_index == 1][0], airsim.condition("night-overcast").vector())
    assert check(reference) == []


def test_reader_returns_what_the_sensor_renders(reference: Path) -> None:
    d = Dataset(reference)
    rows = np.array([45, 3, 77, 3])
    batch = d[rows]
    cfg = DatasetConfig.model_validate(d.manifest["config"])  # the camera and the noise seed it was made with
    with airsim.Sensor("KSFO", camera=cfg.camera(), seed=cfg.seed) as s:
        want = s.render(batch.state[0], d.conditions[batch.condition_index[0]])
    assert np.array_equal(batch.images[0], want)
    assert np.array_equal(batch.images[1], batch.images[3]) and np.array_equal(batch.index, rows)


def test_a_store_size_keeps_the_area_resized_render_and_new_fields_keep_old_digests(
    reference: Path, tmp_path: Path
) -> None:
    import cv2

    small = TINY.model_copy(update={"store_size": (24, 14), "states": StatesSpec(n=4, px_extent="runway")})
    out = tmp_path / "small"
    render_dataset(small, out, workers=0, progress=False)
    d = Dataset(out)
    assert d.images.shape[1:] == (14, 24, 3) and check(out) == []
    with airsim.Sensor("KSFO", camera=small.camera(), seed=small.seed) as s:
        full = s.render(d.state[-1], d.conditions[d.condition_index[-1]])
    assert np.array_equal(d[[len(d) - 1]].images[0], cv2.resize(full, (24, 14), interpolation=cv2.INTER_AREA))
    B = max(airsim.runway(r).half_width_m for r in TINY.runways)
    assert np.abs(d.state[:, 0]).max() < B  # on the runway: no start is already a failure
    # unset fields hash as before they existed: old folders still resume
    ident = Dataset(reference).manifest["identity"]["config"]
    assert "store_size" not in ident and "px_extent" not in ident["states"]
    with pytest.raises(ValueError, match="at most the resolution 48x27; got 96x10"):
        DatasetConfig.model_validate({**TINY.model_dump(), "store_size": (96, 10)})


def test_batches_cover_every_row_once_and_apply_the_transform(reference: Path) -> None:
    d = Dataset(reference)
    for shuffle in (False, True):
        seen = np.concatenate([b.index for b in d.batches(7, shuffle=shuffle, seed=1, chunks_per_group=2)])
        assert sorted(seen.tolist()) == list(range(len(d)))
    means = next(d.batches(5, transform=lambda im: im.reshape(len(im), -1).mean(axis=1))).images
    assert means.shape == (5,)
    shuffled = np.concatenate([b.index for b in d.batches(7, shuffle=True, seed=1)])
    assert not np.array_equal(shuffled, np.arange(len(d)))


def test_a_units_marker_holds_the_crc32c_of_each_image_and_of_its_states(reference: Path) -> None:
    import google_crc32c

    from airsim.datasets import store

    d = Dataset(reference)
    rec = json.loads(store.marker(reference, 1).read_text())
    start, stop = rec["rows"]
    want = [google_crc32c.value(np.asarray(d.images[i]).tobytes()) for i in range(start, stop)]
    want.append(google_crc32c.value(d.state[start:stop].astype(np.float32).tobytes()))
    assert rec["crc32c"] == "".join(f"{c:08x}" for c in want)


def test_check_names_the_changed_row_and_still_verifies_sha256_markers(
    reference: Path, tmp_path: Path
) -> None:
    import hashlib
    import shutil

    import zarr

    from airsim.datasets import store

    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    # a marker as versions before 2026-12-18 wrote it: the SHA-256 of the unit's pixel and state bytes
    d = Dataset(copy)
    rec = json.loads(store.marker(copy, 2).read_text())
    start, stop = rec["rows"]
    h = hashlib.sha256(np.asarray(d.images[start:stop]).tobytes())
    h.update(d.state[start:stop].astype(np.float32).tobytes())
    old = {"sha256": h.hexdigest(), "rows": rec["rows"], "chunk_bytes": rec["chunk_bytes"]}
    store.marker(copy, 2).write_text(json.dumps(old))
    assert check(copy) == []
    images = zarr.open_array(str(copy / "images"), mode="r+")
    images[start + 3] = 255 - np.asarray(images[start + 3])  # one row of unit 2 changed in place
    images[9] = 255 - np.asarray(images[9])  # ... and row 9, in unit 1 (rows 8-15)
    problems = check(copy)
    assert len(problems) == 2, problems
    assert "unit 1 (rows 8-16) crc32c mismatch: rows 9 changed" in problems[0], problems
    assert "unit 2 (rows 16-24) sha256 mismatch" in problems[1], problems


def test_rendering_again_when_complete_does_nothing(reference: Path) -> None:
    before = {p.name: p.stat().st_mtime_ns for p in (reference / "done").iterdir()}
    s = render_dataset(TINY, reference, workers=0, progress=False)
    assert s.rendered == 0 and s.units_done_before == 10
    assert before == {p.name: p.stat().st_mtime_ns for p in (reference / "done").iterdir()}


def test_a_store_records_the_package_versions_and_a_resume_on_others_says_so(
    reference: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    import shutil

    from airsim.infra.provenance import packages

    made = json.loads((reference / "manifest.json").read_text())["packages"]
    assert made == packages() and made["mujoco"] != "missing"
    copy = tmp_path / "ds"
    shutil.copytree(reference, copy)
    man = json.loads((copy / "manifest.json").read_text())
    man["packages"] = {**made, "mujoco": "0.0.1"}
    (copy / "manifest.json").write_text(json.dumps(man))
    with caplog.at_level("WARNING"):
        render_dataset(TINY, copy, workers=0, progress=False)
    assert "mujoco 0.0.1" in caplog.text and f"mujoco {made['mujoco']}" in caplog.text


def test_local_pool_gives_the_same_store_as_one_process(reference: Path, tmp_path: Path) -> None:
    render_dataset(TINY, tmp_path / "pool", workers=2, progress=False)
    _assert_same(reference, tmp_path / "pool")


def test_ray_gives_the_same_store_as_the_local_pool(reference: Path, tmp_path: Path) -> None:
    ray = pytest.importorskip("ray", reason="the ray extra is installed by `make venv`")
    try:
        render_dataset(TINY, tmp_path / "ray", executor="ray", workers=2, progress=False)
    finally:
        ray.shutdown()
    _assert_same(reference, tmp_path / "ray")


def _cli(*args: str, **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "tools.cli", *args],
        cwd=ROOT,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        **kw,
    )  # type: ignore[call-overload]


RENDER_ARGS = [
    "render",
    "--runway",
    "KMWH",
    "--conditions",
    "morning-clear,evening-clear",
    "--n",
    "300",
    "--resolution",
    "64x36",
    "--unit-size",
    "10",
    "--seed",
    "5",
    "--workers",
    "1",
]


def test_a_render_killed_mid_run_resumes_to_the_uninterrupted_store(tmp_path: Path) -> None:
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    proc = _cli(*RENDER_ARGS, "--out", str(killed))
    deadline = time.time() + 120
    while proc.poll() is None and time.time() < deadline and len(list(killed.glob("done/*.json"))) < 5:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and its pool worker, mid-run
    proc.wait()
    n_done = len(list((killed / "done").glob("*.json")))
    assert 0 < n_done < 60, "the render was not interrupted mid-run"
    assert check(killed)  # incomplete: check reports the missing units
    resumed = _cli(*RENDER_ARGS, "--out", str(killed))
    out, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert f"resumed after {n_done} finished units" in out
    assert list(killed.rglob("*.partial")) == []
    full = _cli(*RENDER_ARGS, "--out", str(whole))
    assert full.wait(timeout=300) == 0
    _assert_same(killed, whole)
    assert check(killed) == [] and len(list((killed / "done").glob("*.json"))) == 60


def test_a_worker_that_dies_once_is_retried_and_twice_stops_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, reference: Path
) -> None:
    monkeypatch.setenv("WORKBENCH_KILL_UNIT", "3:1")
    render_dataset(TINY, tmp_path / "once", workers=2, progress=False)
    _assert_same(reference, tmp_path / "once")
    monkeypatch.setenv("WORKBENCH_KILL_UNIT", "3:9")
    with pytest.raises(WorkerDied, match=r"rendering unit\(s\) 3; 9 of 10 units are done"):
        render_dataset(TINY, tmp_path / "always", workers=2, progress=False)
    done = {int(p.stem) for p in (tmp_path / "always" / "done").glob("*.json")}
    assert done == set(range(10)) - {3}  # every other unit still ran and is kept
    monkeypatch.delenv("WORKBENCH_KILL_UNIT")
    render_dataset(TINY, tmp_path / "always", workers=0, progress=False)
    _assert_same(reference, tmp_path / "always")


def test_a_folder_holding_another_dataset_is_refused_naming_the_difference(
    reference: Path, tmp_path: Path
) -> None:
    other = TINY.model_copy(update={"seed": 4})
    with pytest.raises(DatasetMismatch, match=r"config.seed: 3 -> 4.*--overwrite"):
        render_dataset(other, reference, workers=0, progress=False)
    assert check(reference) == []  # nothing written was lost
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    with pytest.raises(OutputRefused, match="not empty"):
        render_dataset(TINY, junk, workers=0, progress=False, overwrite=True)
    assert (junk / "notes.txt").read_text() == "mine"


def test_check_finds_a_truncated_chunk(reference: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    chunk = sorted(p for p in (copy / "images").rglob("*") if p.is_file() and p.name != "zarr.json")[2]
    chunk.write_bytes(chunk.read_bytes()[: chunk.stat().st_size // 2])
    problems = check(copy)
    assert len(problems) == 1 and "unit" in problems[0]
    res = subprocess.run(
        [sys.executable, "-m", "tools.cli", "dataset", "check", str(copy)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 1 and "1 problem" in res.stdout


def test_a_store_whose_lock_is_held_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    from airsim.datasets.lock import LOCK, StoreBusy, writer_lock

    out = tmp_path / "ds"
    out.mkdir()
    # another writer holds it, as a second fresh render into the same folder meets the first
    with writer_lock(out), pytest.raises(StoreBusy, match="is being written by another process"):
        render_dataset(TINY, out, workers=0, progress=False)
    assert [p.name for p in out.iterdir()] == [LOCK]
    render_dataset(TINY, out, workers=0, progress=False)  # the lock went with its holder
    assert check(out) == []


def test_a_render_whose_store_is_replaced_under_it_says_so_and_writes_nothing_into_the_new_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil

    from airsim.datasets import store, writer
    from airsim.datasets.lock import StoreReplaced

    out, other = tmp_path / "ds", TINY.model_copy(update={"seed": 4})
    real = writer.render_unit
    calls = []

    def replaced_after_the_first_unit(plan: object, index: int) -> object:
        calls.append(index)
        if len(calls) == 2:  # another process deletes the folder and renders another dataset into it
            while not store.marker(out, 0).exists():  # once unit 0 is written (on the writer's thread)
                time.sleep(0.01)
            shutil.rmtree(out)
            monkeypatch.setattr(writer, "render_unit", real)
            render_dataset(other, out, workers=0, progress=False)
        return real(plan, index)  # type: ignore[arg-type]

    monkeypatch.setattr(writer, "render_unit", replaced_after_the_first_unit)
    with pytest.raises(StoreReplaced, match="deleted or replaced by another process"):
        render_dataset(TINY, out, workers=0, progress=False)
    assert check(out) == [] and Dataset(out).manifest["config"]["seed"] == 4  # the new store, untouched
    (tmp_path / "ref").mkdir()
    render_dataset(other, tmp_path / "ref" / "ds", workers=0, progress=False)
    _assert_same(out, tmp_path / "ref" / "ds")


def test_a_full_disk_is_one_error_naming_it_and_the_rerun_resumes(
    reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    from airsim.datasets import writer
    from airsim.datasets.limits import ResourceExhausted

    real, written = writer.write_json_atomic, []

    def full_after_three_markers(path: Path, obj: object) -> None:
        if "done" in Path(path).parts:
            if len(written) == 3:
                raise OSError(errno.ENOSPC, "No space left on device", str(path))
            written.append(path)
        real(path, obj)

    monkeypatch.setattr(writer, "write_json_atomic", full_after_three_markers)
    out = tmp_path / "ds"
    with pytest.raises(
        ResourceExhausted, match=r"is full \(ENOSPC.*; 3 of 10 units are done and kept; free space"
    ):
        render_dataset(TINY, out, workers=0, progress=False)
    monkeypatch.setattr(writer, "write_json_atomic", real)
    assert render_dataset(TINY, out, workers=0, progress=False).units_done_before == 3
    _assert_same(out, reference)


def test_a_unit_must_fit_one_chunk_of_the_codec() -> None:
    with pytest.raises(ValueError, match=r"got 64 x 4096x4096x3 = 3,221,225,472 bytes: use --unit-size 42"):
        DatasetConfig(resolution=(4096, 4096))
    DatasetConfig(resolution=(4096, 4096), unit_size=42)  # 2,113,929,216 bytes: fits
