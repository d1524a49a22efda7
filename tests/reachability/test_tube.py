"""Tube queries: volume and slices agree with membership, storage round trip, errors for bad queries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from reachability import GridBRT, ReachableSet, Tube
from tests.cli_run import run_here
from tests.reachability.conftest import CONDITIONS


@pytest.fixture(params=["nrt", "grid"])
def tube(request: pytest.FixtureRequest) -> ReachableSet:
    return request.getfixturevalue(request.param)  # type: ignore[no-any-return]


def test_value_contains_and_failure_set(tube: ReachableSet) -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(tube.domain.lower, tube.domain.upper, (5000, 3))
    v = tube.value(x, "morning-clear")
    assert v.shape == (5000,) and np.isfinite(v).all()
    np.testing.assert_array_equal(tube.contains(x, "morning-clear"), v <= 0)
    # V <= l(x): the failure set |px| >= B lies in the tube
    outside = np.abs(x[:, 0]) >= 10.0
    assert tube.contains(x[outside], "morning-clear").all()
    # a state on the centreline heading straight stays on the runway
    assert not tube.contains([[0.0, 150.0, 0.0]], "morning-clear")[0]
    # the condition by name, by 'hour=..,cloud=..' and by parameter vector
    np.testing.assert_array_equal(tube.value(x[:10], [22.5, 0.9]), tube.value(x[:10], "night-overcast"))
    np.testing.assert_array_equal(
        tube.value(x[:10], "hour=22.5,cloud=0.9"), tube.value(x[:10], "night-overcast")
    )


def test_volume_and_slice_agree_with_contains(tube: ReachableSet) -> None:
    c = "night-overcast"
    n = (60, 4, 60)  # cell edges at |px| = B
    # volume = mean membership of the cell centres; by Monte Carlo within its sampling error
    vol = tube.volume(c, n)
    assert vol == pytest.approx(tube.contains(tube.cell_centres(n), c).mean())
    rng = np.random.default_rng(1)
    x = rng.uniform(tube.domain.lower, tube.domain.upper, (40_000, 3))
    assert vol == pytest.approx(tube.contains(x, c).mean(), abs=0.01)
    # all of |px| >= B is in the tube: vol = (1 - B/X) + (B/X) vol_safe_start
    B, X = tube.domain.half_width_m, tube.domain.domain_half_width_m
    assert vol == pytest.approx((1 - B / X) + B / X * tube.volume_safe_start(c, n), abs=0.02)
    # a slice is V on its (theta, px) grid
    values, extent = tube.slice(c, py=180.0, n_px=31, n_theta=21)
    assert values.shape == (21, 31) and extent == (-15.0, 15.0, -30.0, 30.0)
    px, th = np.linspace(-15, 15, 31), np.linspace(-30, 30, 21)
    i, j = 14, 27
    np.testing.assert_allclose(values[i, j], tube.value([[px[j], 180.0, th[i]]], c)[0], atol=1e-6)
    T, P = np.meshgrid(th, px, indexing="ij")
    states = np.stack([P.ravel(), np.full(P.size, 180.0), T.ravel()], 1)
    np.testing.assert_array_equal((values <= 0).ravel(), tube.contains(states, c))
    # heading toward the left edge near it is unsafe, heading back is safe
    assert values[-1, -3] <= 0 < values[0, -8]


def test_volumes_at_every_level_evaluate_the_tube_once_per_condition_and_equal_its_membership(
    tube: ReachableSet, monkeypatch: pytest.MonkeyPatch
) -> None:
    c, n = "night-overcast", (30, 3, 31)  # cells no other test asks for: nothing cached yet
    x = tube.cell_centres(n, safe_start=True)
    direct = tube.value(x, c)
    calls: list[int] = []
    real = type(tube).value
    monkeypatch.setattr(
        type(tube), "value", lambda self, s, d, *a: calls.append(len(s)) or real(self, s, d, *a)
    )
    for level in (0.0, 0.5, 2.0):  # a calibrated tube's volumes reuse the base's values at the cells
        grown = tube.at_level(level)
        assert grown.volume_safe_start(c, n) == pytest.approx((direct - level <= 0).mean())
        assert grown.compare(tube, c, n)["volume_reference"] == pytest.approx((direct <= 0).mean())
    assert calls == [len(x)]  # one evaluation of the tube for all of them


def test_nrt_save_load_round_trip(nrt: Tube, tmp_path: Path) -> None:
    nrt.save(tmp_path / "tube")
    back = Tube.load(tmp_path / "tube")
    x = np.random.default_rng(2).uniform(nrt.domain.lower, nrt.domain.upper, (3000, 3))
    for c in CONDITIONS:
        np.testing.assert_array_equal(back.value(x, c), nrt.value(x, c))
    card = back.card_json()
    assert card["architecture"]["hidden"] == 64 and card["architecture"]["form"] == "exact"
    assert card["conditions"]["names"] == CONDITIONS and card["domain"]["half_width_m"] == 10.0
    assert len(card["training"]["data_sha256"]) == 64 and card["metrics"]["residual_mean"] > 0
    # weights are a plain state_dict: weights_only loading
    state = torch.load(tmp_path / "tube" / "model.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


def test_value_at_time_zero_is_the_margin(nrt: Tube) -> None:
    x = np.random.default_rng(3).uniform(nrt.domain.lower, nrt.domain.upper, (1000, 3))
    np.testing.assert_allclose(nrt.value(x, CONDITIONS[0], time_s=0.0), 10.0 - np.abs(x[:, 0]), atol=1e-5)


@pytest.mark.parametrize(
    ("state", "message"),
    [
        (
            [16.0, 150.0, 0.0],
            r"must lie in the domain \(px in \[-15, 15\], py in \[100, 300\], theta in \[-30, 30\]\); row 0 has px = 16",
        ),
        ([0.0, 320.0, 0.0], "row 0 has py = 320"),
        ([0.0, 150.0, -31.0], "row 0 has theta = -31"),
        ([0.0, np.nan, 0.0], "must be finite"),
    ],
)
def test_queries_outside_the_domain(tube: ReachableSet, state: list[float], message: str) -> None:
    with pytest.raises(ValueError, match=message) as err:
        tube.value([state], "morning-clear")
    assert "\n" not in str(err.value)


def test_unknown_condition_lists_the_valid_ones(tube: ReachableSet) -> None:
    with pytest.raises(
        ValueError,
        match=r"one of this tube's conditions \(morning-clear, night-overcast\); got 'evening-clear'",
    ):
        tube.contains([[0.0, 150.0, 0.0]], "evening-clear")
    with pytest.raises(ValueError, match="got parameters"):
        tube.value([[0.0, 150.0, 0.0]], [12.0, 0.5])


def test_grid_is_a_reachable_set(grid: GridBRT) -> None:
    assert isinstance(grid, ReachableSet) and grid.dt == 0.1 and grid.conditions == CONDITIONS


def test_a_condition_is_accepted_as_a_name_a_point_or_its_parameters(tube: ReachableSet) -> None:
    import airsim

    x = np.array([[2.0, 150.0, 10.0], [-9.0, 120.0, -25.0]])
    name = CONDITIONS[0]
    point = airsim.condition(name)
    by_name = tube.value(x, name)
    assert np.array_equal(tube.value(x, point), by_name)  # what the annotation promises
    assert np.array_equal(tube.value(x, point.vector()), by_name)
    assert np.array_equal(tube.contains(x, point), by_name <= 0)


def _workbench(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str
) -> tuple[int, str]:
    """Run the `workbench` CLI in this process: (exit code, stderr)."""
    rc, _, err = run_here(monkeypatch, capsys, *args)
    return rc, err


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def finished_tube(tmp_path: Path) -> tuple[Path, list[str]]:
    """A 6-step tube of a tiny sampled policy trained by `tube train`, and the arguments that made it."""
    from airsim.taxinet import TrueStateController
    from reachability import sample_state_policy

    sample_state_policy(TrueStateController(), "KMWH", ["morning-clear"], grid=(5, 2, 5)).save(tmp_path / "s")
    args = ["tube", "train", "--samples", str(tmp_path / "s"), "--out", str(tmp_path / "tube"), "--preset",
            "fast", "--hidden", "8", "--layers", "1", "--points", "64", "--supervise", "0"]  # fmt: skip
    return tmp_path / "tube", args


def test_a_shorter_rerun_into_a_finished_tube_is_refused_and_keeps_its_card_true(
    finished_tube: tuple[Path, list[str]], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out, args = finished_tube
    code, err = _workbench(monkeypatch, capsys, *args, "--iterations", "6")
    assert code == 0, err
    before = _snapshot(out)
    code, err = _workbench(monkeypatch, capsys, *args, "--iterations", "3")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err
    assert "`iterations` must be at least the checkpoint's 6 steps" in lines[0] and "--fresh" in lines[0]
    assert _snapshot(out) == before  # the 6-step weights and the card that says 6
    import json

    assert json.loads((out / "card.json").read_text())["training"]["steps_done"] == 6


def test_a_truncated_tube_checkpoint_is_one_line_naming_the_file(
    finished_tube: tuple[Path, list[str]], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out, args = finished_tube
    assert _workbench(monkeypatch, capsys, *args, "--iterations", "4")[0] == 0
    (ckpt,) = (out / "checkpoints").glob("checkpoint-*.pt")
    ckpt.write_bytes(ckpt.read_bytes()[:300])
    before = _snapshot(out)
    code, err = _workbench(monkeypatch, capsys, *args, "--iterations", "8")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert str(ckpt) in lines[0] and "cannot be read" in lines[0] and "--fresh" in lines[0]
    assert _snapshot(out) == before
    (out / "model.pt").write_bytes((out / "model.pt").read_bytes()[:100])  # the tube's own weights, truncated
    with pytest.raises(ValueError, match=r"card.json must match model.pt") as bad:
        Tube.load(out)
    assert "\n" not in str(bad.value)
