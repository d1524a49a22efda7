"""`workbench view RUN`: one recording of a whole study run, read back with rerun's own reader."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import torch

from airsim.loop.rollout import Trajectories, run
from airsim.taxinet import TrueStateController
from reachability import SpeedPolicy, TrainConfig, sample_state_policy, train, train_speed
from tests.cli_run import cli
from tests.tools.test_rerun_log import STARTS, column, read, seconds, views
from tools.rerun_log.study import FRAME_SIZE, study_recording

CONDITIONS = ["morning-clear", "night-clear"]


def _stage(run_dir: Path, name: str, artifacts: dict[str, str]) -> None:
    (run_dir / name).mkdir(parents=True, exist_ok=True)
    record = {"key": "k", "status": "done", "result": {"artifacts": artifacts}}
    (run_dir / name / "stage.json").write_text(json.dumps(record))


@pytest.fixture(scope="module")
def study_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run folder as `workbench study` leaves it: a tube, rollouts, and a pipeline's paths with flags."""
    root = tmp_path_factory.mktemp("run")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        samples = sample_state_policy(TrueStateController(), "KMWH", CONDITIONS, grid=(21, 3, 21))
        train(
            samples,
            TrainConfig(hidden=32, layers=2, iterations=200, points=1024),
            out=root / "tube" / "nrt",
            progress=False,
        )
        slow = SpeedPolicy.from_samples(samples, samples.condition_index == 1, 1.0)  # flagged at night
        small = TrainConfig(
            hidden=16, layers=2, iterations=20, points=256, supervise_points=256, supervise_pool=512
        )
        train_speed(slow, small, out=root / "mitigation" / "speed_tube", progress=False)
    finally:
        torch.set_num_threads(threads)
    _stage(root, "tube", {"tube": "tube/nrt"})
    traj = run(TrueStateController(), "KMWH", "night-clear", STARTS, horizon=2.0)
    traj.save(root / "rollouts" / "night-clear")
    _stage(root, "rollouts", {"trajectories[night-clear]": "rollouts/night-clear"})
    n, t = traj.controls.shape
    flags = np.zeros((n, t), bool)
    flags[:, 5:] = True
    piped = dataclasses.replace(traj, flags=flags, speeds=np.where(flags, 4.5, 5.0))
    piped.save(root / "mitigation" / "paths_pipeline_speed")
    _stage(root, "mitigation", {"speed_tube": "mitigation/speed_tube"})
    return root


def test_one_recording_holds_the_tube_in_state_space_every_set_and_their_frames(
    study_run: Path, tmp_path: Path
) -> None:
    res = cli("view", str(study_run), "--out", str(tmp_path / "study.rrd"))
    assert res.returncode == 0, res.stderr
    path = tmp_path / "study.rrd"  # --out is honoured
    reader = rr.chunk.RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["runway-workbench-study"]
    paths = set(reader.store().schema().entity_paths())
    chunks = read(path)
    traj = Trajectories.load(study_run / "rollouts" / "night-clear")
    for c in CONDITIONS:
        assert f"/slices/tube/{c}" in paths
    assert "/state/night-clear/tube/tube" in paths  # the V = 0 surface, where the tube crosses zero
    assert (
        "/slices/speed_tube/night-clear" in paths
    )  # the speed pipeline's four-state tube, at its start speed
    for key in ("rollouts.night-clear", "mitigation.paths_pipeline_speed"):
        for n in range(len(traj.failed)):
            (strip,) = column(chunks[f"/state/night-clear/paths/{key}/{n}"], "LineStrips3D:strips")[0]
            ok = np.isfinite(traj.states[n]).all(axis=-1)
            np.testing.assert_allclose(np.asarray(strip), traj.states[n, ok], atol=1e-3)  # (px, py, theta)
        assert f"/sets/{key}/world/runway/pavement" in paths
    # frames re-rendered for the failed aircraft first, on the time timeline where the policy was asked
    failed = int(np.flatnonzero(traj.failed)[0])
    cam = chunks[f"/sets/rollouts.night-clear/camera/{failed}"]
    asked = np.isfinite(traj.controls[failed]) & np.isfinite(traj.states[failed]).all(axis=-1)
    np.testing.assert_allclose(seconds(cam), traj.times[asked], atol=1e-9)
    jpeg = column(cam, "EncodedImage:blob")[0][0]
    import cv2

    img = cv2.imdecode(np.frombuffer(bytes(jpeg), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (FRAME_SIZE[1], FRAME_SIZE[0], 3) and img.std() > 5  # a real frame, not a blank
    flag = [
        s[0] for s in column(chunks["/sets/mitigation.paths_pipeline_speed/series/flag/0"], "Scalars:scalars")
    ]
    assert flag[:5] == [0.0] * 5 and set(flag[5:]) == {1.0}
    v = views(path)
    assert ("3D", "/state/night-clear") in v and ("3D", "/sets/rollouts.night-clear/world") in v
    assert ("TimeSeries", "/sets/mitigation.paths_pipeline_speed/series/speed") in v
    assert ("TimeSeries", "/sets/rollouts.night-clear/series/speed") not in v  # no pipeline there
    assert ("2D", f"/sets/rollouts.night-clear/camera/{failed}") in v and ("TextDocument", "/legend") in v


def test_the_default_file_is_in_the_run_and_bad_targets_are_one_line(study_run: Path, tmp_path: Path) -> None:
    assert study_recording(study_run, frames_per_set=0) == study_run / "study.rrd"
    res = cli("view", str(study_run), "--out", str(tmp_path / "study.txt"))
    assert res.returncode == 2 and "`--out` must end in .rrd" in res.stderr
    (tmp_path / "empty").mkdir()
    res = cli("view", str(tmp_path / "empty"))
    assert res.returncode == 2 and "is not a study run" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
