"""The history detector: its features read a misread motion, its data rows end the controller's own closed loop,
and the comparison calibrates every detector on the same failures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from airsim.infra.errors import InputError
from airsim.loop.dynamics import CONTROL_PERIOD_S, SPEED_MPS
from safety.detector.calib_rows import DrawnRows
from safety.detector.data import DetectorDataConfig, SplitSpec, split_config
from safety.detector.history import HistoryDetector, feature_count, history_features
from safety.detector.history_data import History, build_history_data, load_history, preroll
from safety.detector.history_fit import DETECTORS, compare_history, train_history_detector
from safety.detector.metrics import auroc
from safety.detector.training import DetectorTrainConfig
from tests.safety.conftest import CONDITIONS

K = 3


def _consistent(n: int, seed: int) -> History:
    """Histories whose estimates move exactly as the dynamics say under their yaw rates (small-angle step)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-0.3, 0.3, (n, K))
    e = np.empty((n, K + 1, 2))
    e[:, 0] = rng.uniform([-8, -20], [8, 20], (n, 2))
    for j in range(K):
        e[:, j + 1, 0] = e[:, j, 0] + SPEED_MPS * CONTROL_PERIOD_S * np.sin(np.deg2rad(e[:, j, 1]))
        e[:, j + 1, 1] = e[:, j, 1] + np.rad2deg(u[:, j] * CONTROL_PERIOD_S)
    return History(e, u)


def test_residuals_are_zero_when_the_estimates_move_as_the_dynamics_say_and_show_a_jump() -> None:
    h = _consistent(50, 0)
    f = history_features(h)
    assert f.shape == (50, feature_count(K))
    residual = f[:, 2 + 2 * K : 2 + 4 * K]
    assert np.abs(residual).max() < 1e-4
    jumped = History(h.estimates.copy(), h.controls)
    jumped.estimates[:, -1, 0] += 2.0  # the last frame read 2 m off
    r = history_features(jumped)[:, 2 + 2 * K : 2 + 4 * K]
    assert np.allclose(r[:, -2], 2.0 / 0.5, atol=1e-3)  # the last step's CTE residual, in its scale


def test_bad_history_is_refused_with_its_shape() -> None:
    h = _consistent(4, 1)
    with pytest.raises(InputError, match="finite estimates"):
        history_features(History(h.estimates[:, :-1], h.controls))
    bad = h.estimates.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        history_features(History(bad, h.controls))


def test_the_history_alone_learns_a_misread_motion_and_saves_and_loads(tmp_path: Path) -> None:
    """Label 1 where the last estimate jumped: a detector of the features alone ranks held-out rows by it."""
    h = _consistent(1200, 2)
    y = (np.arange(1200) % 4 == 0).astype(np.int8)
    h.estimates[y == 1, -1, 0] += np.random.default_rng(3).choice([-1.5, 1.5], int(y.sum()))
    f = history_features(h)
    x = np.zeros((1200, 3, 50, 90), np.uint8)  # no frame: frame=False ignores it
    cfg = DetectorTrainConfig(epochs=6, seed=0)
    det, _ = train_history_detector(x[:800], f[:800], y[:800], cfg, frame=False, progress=False)
    s = det.score_inputs(x[800:], f[800:])
    assert auroc(s, y[800:]) > 0.95
    path = det.save(tmp_path / "hd")
    again = HistoryDetector.load(path)
    assert np.allclose(again.score_inputs(x[800:], f[800:]), s)
    with pytest.raises(InputError):
        det.save(tmp_path / "hd")  # no overwrite without asking


HISTORY_DATA = DetectorDataConfig(
    train=SplitSpec(runways=("KMWH",), conditions=CONDITIONS, n=160),
    calib=SplitSpec(runways=("KMWH",), conditions=CONDITIONS, n=200),
    test=SplitSpec(runways=("KMWH",), conditions=CONDITIONS, n=60),
    resolution=(180, 100),
    states="domain",
    confirm_band_m=0.0,
    seed=0,
)


@pytest.fixture(scope="module")
def history_data(tube_dir: Path, tiny_controller: Path, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("hist") / "data"
    return build_history_data(
        [tube_dir], out, tiny_controller, HISTORY_DATA, steps=K, workers=0, progress=False
    )


def test_history_rows_end_the_controllers_own_closed_loop(history_data, tiny_controller: Path) -> None:  # type: ignore[no-untyped-def]
    from airsim.loop import rollout
    from airsim.taxinet import load

    drawn = DrawnRows.of(split_config(HISTORY_DATA, "test", 2))
    ends, alive, _ = preroll(drawn, str(tiny_controller), K, resolution=(180, 100), workers=0)
    keep = alive & (np.abs(ends.state[:, 2]) <= 30.0)  # on the runway, and headed within the domain
    te = history_data.split("test")
    assert np.allclose(te.dataset.state, ends.state[keep], atol=1e-5)  # every row where its loop went
    assert history_data.manifest["counts"]["test"]["dropped_in_preroll"] == int((~keep).sum()) > 0
    i = int(np.flatnonzero(keep)[0])
    ctrl = load(tiny_controller)
    cond = CONDITIONS[int(drawn.condition_index[i])]
    tr = rollout.run(ctrl, "KMWH", cond, drawn.state[i : i + 1], horizon=K * 0.1, resolution=(180, 100))
    assert np.allclose(te.dataset.state[0], tr.states[0, K], atol=1e-4)  # alone, it flies the same way
    hist = load_history(history_data, "test")
    assert np.allclose(hist.estimates[0, :K], tr.estimates[0, :K], atol=1e-4)
    assert np.allclose(hist.controls[0], tr.controls[0, :K], atol=1e-5)
    frame_est = ctrl.estimate(te.dataset[np.array([0])].images)
    assert np.allclose(hist.estimates[0, K], frame_est[0], atol=1e-4)  # the last estimate: on the row's frame


def test_every_detector_is_calibrated_on_the_same_failures(history_data) -> None:  # type: ignore[no-untyped-def]
    rows = compare_history(history_data, DetectorTrainConfig(epochs=2, seed=0), alpha=0.2, progress=False)
    assert [r.detector for r in rows] == list(DETECTORS)
    n = {r.calib_failures for r in rows}
    assert n == {len(history_data.calibration_rows()[0])}
    for r in rows:
        assert 0.0 < r.threshold < 1.0 and 0.0 <= r.recall <= 1.0
        assert set(r.groups) == {f"KMWH {c}" for c in CONDITIONS}


def test_a_preroll_longer_than_two_seconds_is_refused(
    tube_dir: Path, tiny_controller: Path, tmp_path: Path
) -> None:
    with pytest.raises(InputError, match="steps"):
        build_history_data([tube_dir], tmp_path / "d", tiny_controller, HISTORY_DATA, steps=25, workers=0)
    assert not (tmp_path / "d").exists()


def test_a_rebuild_reuses_its_preroll_and_gives_the_same_data(  # type: ignore[no-untyped-def]
    history_data, tube_dir: Path, tiny_controller: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import safety.detector.history_data as hd

    def flown(*args: object, **kwargs: object) -> None:
        raise AssertionError("the pre-roll was flown again")

    before = load_history(history_data, "test").estimates.copy()
    monkeypatch.setattr(hd, "preroll", flown)
    again = build_history_data(
        [tube_dir], history_data.path, tiny_controller, HISTORY_DATA, steps=K, workers=0, progress=False
    )
    assert np.array_equal(load_history(again, "test").estimates, before)
    assert again.digest == history_data.digest
