"""Incremental retraining: failure states mined from a tube, the upsampled training set, retrain and its CLI."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from airsim.datasets import Dataset
from airsim.taxinet import load
from airsim.taxinet.training import split_indices
from airsim.taxinet.training_set import part_groups, retraining_rows, training_parts
from reachability import Tube
from safety.mining import mine_failure_states
from safety.retrain import fine_tuning_seed, retrain
from tests.cli_run import cli

CONDITIONS = ("morning-clear", "night-overcast")  # those of the `tube_dir` fixture
SMALL = (180, 100)


@pytest.fixture(scope="module")
def tube(tube_dir: Path) -> Tube:
    return Tube.load(tube_dir)


def test_mined_states_lie_in_the_tube_start_safe_and_repeat_with_the_seed(tube: Tube) -> None:
    B = tube.domain.half_width_m
    mined = mine_failure_states(tube, CONDITIONS, 300, seed=3)
    for c, x in mined.items():
        assert x.shape == (300, 3)
        assert (np.abs(x[:, 0]) < B).all() and tube.contains(x, c).all()
        assert (x[:, 0] > 0).any() and (x[:, 0] < 0).any()  # both edges of the runway
    again = mine_failure_states(tube, CONDITIONS[::-1], 300, seed=3)  # order of conditions does not matter
    assert all(np.array_equal(again[c], mined[c]) for c in CONDITIONS)
    other = mine_failure_states(tube, CONDITIONS[:1], 300, seed=4)
    assert not np.array_equal(other[CONDITIONS[0]], mined[CONDITIONS[0]])
    narrow = mine_failure_states(tube, CONDITIONS[:1], 50, py_range_m=(100, 250), theta_range_deg=(-20, 20))
    x = narrow[CONDITIONS[0]]
    assert (x[:, 1] >= 100).all() and (x[:, 1] <= 250).all() and (np.abs(x[:, 2]) <= 20).all()


def test_a_too_small_tube_region_is_a_one_line_error_with_its_share(tube: Tube) -> None:
    c = CONDITIONS[0]
    with pytest.raises(ValueError) as err:
        mine_failure_states(tube, [c], 20_000, max_draws=20_000)
    msg = str(err.value)
    assert "\n" not in msg and repr(c) in msg and "lower `n` or raise `max_draws`" in msg, msg
    share = float(re.search(r"covers ([0-9.e-]+)% of", msg).group(1)) / 100  # type: ignore[union-attr]
    # the share found by sampling agrees with the tube's own midpoint volume of the safe starts
    assert share == pytest.approx(tube.volume_safe_start(c), abs=0.01)
    assert re.search(r"\(\d+ found in 20000 draws\)", msg), msg
    with pytest.raises(
        ValueError,
        match=r"`conditions` must be among the tube's \(morning-clear, night-overcast\); got 'evening-clear'",
    ):
        mine_failure_states(tube, ["evening-clear"], 10)


def test_retraining_rows_give_the_share_exactly_up_to_rounding() -> None:
    for n_original, n_mined, share in (
        (100, 20, 0.3),
        (100, 100, 0.3),
        (2400, 2000, 0.3),
        (7, 3, 0.5),
        (1000, 50, 0.05),
    ):
        rows = retraining_rows(n_original, n_mined, share, seed=1)
        m = len(rows)
        assert abs(m / (n_original + m) - share) <= 0.5 / (n_original + m)
        assert rows.min() >= 0 and rows.max() < n_mined
        if m >= n_mined:  # upsampling: every mined image at least once
            assert set(rows.tolist()) == set(range(n_mined))
        else:  # a subset without repeats
            assert len(np.unique(rows)) == m
        assert np.array_equal(rows, retraining_rows(n_original, n_mined, share, seed=1))
    assert len(retraining_rows(100, 20, 0.3)) == 43  # round(0.3 / 0.7 * 100)
    for bad in (0.0, 1.0, 1.5, -0.2):
        with pytest.raises(ValueError, match=rf"`share` must be in \(0, 1\); got {bad}\."):
            retraining_rows(100, 20, bad)
    with pytest.raises(ValueError, match="`share` must add at least one mined row to 10 original rows"):
        retraining_rows(10, 5, 0.01)


# --- end to end on a tiny controller -----------------------------------------------------------
@pytest.fixture(scope="module")
def base(tiny_controller: Path) -> Path:
    return tiny_controller


@pytest.fixture(scope="module")
def first(base: Path, tube_dir: Path) -> tuple[Path, dict[str, Any]]:
    out = base.with_name("ctrl1")
    return retrain(
        base, tube_dir, out, conditions=CONDITIONS, n=50, share=0.5, epochs=40, workers=0, progress=False
    )


def test_retrain_mines_renders_labels_and_records_the_iteration(
    base: Path, tube_dir: Path, first: tuple[Path, dict[str, Any]]
) -> None:
    path, card = first
    parent = json.loads(base.with_suffix(".json").read_text())
    rt = card["retraining"]
    assert card["iteration"] == 1 and rt["iteration"] == 1 and rt["earlier"] == []
    assert rt["parent"]["weights_sha256"] == parent["weights_sha256"]
    assert card["training_data"] == parent["training_data"]
    assert card["recipe"]["train"] == {
        **parent["recipe"]["train"],
        "epochs": 40,
        "seed": fine_tuning_seed(0, 1),
    }
    assert rt["tube"]["path"] == str(tube_dir.resolve()) and len(rt["tube"]["digest"]) == 16
    assert {c: m["n"] for c, m in rt["mined"].items()} == dict.fromkeys(CONDITIONS, 50)
    assert rt["share"] == 0.5 and rt["rows"] == {
        "original": 200,
        "mined": 200,
        "total": 400,
        "mined_share": 0.5,
    }
    tube = Tube.load(tube_dir)
    for c, m in rt["mined"].items():
        assert Path(m["path"]) == path.with_name("ctrl1.mined") / c
        ds = Dataset(m["path"])
        assert ds.complete and ds.conditions == [c] and ds.images.shape[1:] == (100, 180, 3)
        assert ds.manifest["digest"] == m["digest"]
        x = ds.state.astype(np.float64)
        assert tube.contains(x, c).all() and (np.abs(x[:, 0]) < 10).all()
        assert (x[:, 1] <= 250).all()  # mined where the controller was trained, not in the tube's py > 250
    # the training set rebuilt from the card: the stated share, every mined image at least once
    parts = training_parts(card)
    assert [p.source for p in parts] == ["original", "mined, iteration 1", "mined, iteration 1"]
    n_mined = sum(len(p.rows) for p in parts[1:])
    assert n_mined / sum(len(p.rows) for p in parts) == 0.5
    assert all(set(p.rows.tolist()) == set(range(50)) for p in parts[1:])
    ctrl = load(path)  # the weights match the card, and it predicts
    est = ctrl.estimate(Dataset(rt["mined"][CONDITIONS[0]]["path"])[:5].images)
    assert est.shape == (5, 2) and np.isfinite(est).all()
    assert {r["source"] for r in card["val_per_condition"]} == {"original", "mined, iteration 1"}


def test_a_split_over_source_frames_keeps_every_copy_on_one_side() -> None:
    groups = np.repeat(np.arange(50), np.arange(50) % 4 + 1)  # frames repeated 1-4 times, as upsampling does
    val, tr = split_indices(len(groups), 0.2, 3, groups)
    assert not set(groups[val]) & set(groups[tr])
    assert len(val) == len(set(groups[val])) == 10  # one row per validation frame: 20% of the 50 frames
    assert set(groups[val]) | set(groups[tr]) == set(range(50)) and len(tr) + len(val) < len(groups)
    plain = split_indices(len(groups), 0.2, 3)  # without groups: the split over rows, as before
    order = np.random.default_rng(3).permutation(len(groups))
    assert np.array_equal(plain[0], order[: round(0.2 * len(groups))])


def test_no_validation_image_equals_a_training_image_after_upsampling(
    first: tuple[Path, dict[str, Any]],
) -> None:
    _, card = first
    parts = training_parts(card)
    images = np.concatenate(
        [p.dataset[p.rows].images for p in parts]
    )  # (400, H, W, 3): 100 mined, twice each
    rows = np.concatenate([p.rows for p in parts])
    assert len(np.unique(rows[200:])) < 200  # the mined part holds copies
    train_cfg = card["recipe"]["train"]
    val, tr = split_indices(len(images), train_cfg["val_fraction"], train_cfg["seed"], part_groups(parts))
    assert card["metrics"]["n_val"] == len(val) and card["metrics"]["n_train"] == len(tr)
    seen = {images[i].tobytes() for i in tr}
    assert not [i for i in val if images[i].tobytes() in seen]


def test_each_seed_varies_the_mined_sample_and_the_fine_tunings_shuffle(
    base: Path, tube_dir: Path, first: tuple[Path, dict[str, Any]]
) -> None:
    path, card = first
    _, other = retrain(
        base, tube_dir, path.with_name("ctrl1-seed1"), conditions=CONDITIONS, n=50, share=0.5, epochs=1, seed=1,
        workers=0, progress=False,
    )  # fmt: skip
    assert other["recipe"]["train"]["seed"] == fine_tuning_seed(1, 1) != card["recipe"]["train"]["seed"]
    for c in CONDITIONS:
        a, b = (Dataset(k["retraining"]["mined"][c]["path"]).state for k in (card, other))
        assert not np.array_equal(a, b)
    assert fine_tuning_seed(0, 2) not in (fine_tuning_seed(0, 1), fine_tuning_seed(1, 1))


def test_a_second_iteration_accumulates_the_failures(
    tube_dir: Path, first: tuple[Path, dict[str, Any]]
) -> None:
    path, card = first
    path2, card2 = retrain(
        path, tube_dir, path.with_name("ctrl2"), conditions=CONDITIONS[:1], n=50, share=0.3, epochs=40, workers=0,
        progress=False,
    )  # fmt: skip
    rt = card2["retraining"]
    assert card2["iteration"] == 2 and rt["parent"]["weights_sha256"] == card["weights_sha256"]
    assert [e["iteration"] for e in rt["earlier"]] == [1]
    m = round(0.3 / 0.7 * 400)
    assert rt["rows"] == {"original": 400, "mined": m, "total": 400 + m, "mined_share": m / (400 + m)}
    parts = training_parts(card2)
    assert [p.source for p in parts][-1] == "mined, iteration 2" and sum(
        len(p.rows) for p in parts
    ) == 400 + m
    first_states = Dataset(card["retraining"]["mined"][CONDITIONS[0]]["path"]).state
    assert not np.array_equal(
        Dataset(rt["mined"][CONDITIONS[0]]["path"]).state, first_states
    )  # fresh failures
    assert load(path2).estimate(parts[-1].dataset[:2].images).shape == (2, 2)


def test_retrain_refuses_bad_inputs_in_one_line_before_rendering(
    base: Path, tube_dir: Path, tmp_path: Path
) -> None:
    with pytest.raises(ValueError, match="`out` must differ from the controller retrained"):
        retrain(base, tube_dir, base.with_suffix(""), conditions=CONDITIONS)
    with pytest.raises(
        ValueError, match=r"must be among the tube's \(morning-clear, night-overcast\); got 'night-clear'"
    ):
        retrain(base, tube_dir, tmp_path / "c")  # the paper's default conditions are not in this tube
    other = tmp_path / "katl-tube"
    shutil.copytree(tube_dir, other)
    card = json.loads((other / "card.json").read_text())
    card["domain"]["runway"] = "KATL"
    (other / "card.json").write_text(json.dumps(card))
    with pytest.raises(
        ValueError,
        match=r"`tube` must be on a runway the controller was trained on \(KMWH\); got a tube of KATL",
    ):
        retrain(base, other, tmp_path / "c", conditions=CONDITIONS)
    assert not list(tmp_path.glob("c*"))  # nothing was written


def test_controller_retrain_command(base: Path, tube_dir: Path, first: tuple[Path, dict[str, Any]]) -> None:
    out = base.with_name("ctrl1-cli")
    mined = base.with_name("ctrl1.mined")  # the renders of `first`: resumed, nothing to render again
    res = cli(
        "controller", "retrain", "--controller", str(base), "--tube", str(tube_dir), "--out", str(out),
        "--conditions", ",".join(CONDITIONS), "--n", "50", "--share", "0.5", "--epochs", "40", "--workers", "0",
        "--mined-dir", str(mined),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "mined failure states per condition: morning-clear 50, night-overcast 50" in res.stdout
    assert "training set: 400 images = 200 earlier + 200 mined (mined share 0.500)" in res.stdout
    assert "validation RMSE (held-out frames, no copy in training): CTE" in res.stdout
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["retraining"]["mined"] == first[1]["retraining"]["mined"]
    same = zip(load(out).model.state_dict().values(), load(first[0]).model.state_dict().values(), strict=True)
    assert all(torch.equal(a, b) for a, b in same)  # same recipe, same data: the same network
    res = cli(
        "controller",
        "retrain",
        "--controller",
        str(base),
        "--tube",
        str(tube_dir),
        "--out",
        str(out),
        "--overwrite",
        "--share",
        "1.5",
    )
    assert res.returncode == 2
    assert res.stderr.strip() == "error: `--share` must be in (0, 1); got 1.5."


def test_fine_tuning_starts_from_the_parents_weights_and_keeps_its_normalisation(
    base: Path, first: tuple[Path, dict[str, Any]]
) -> None:
    from airsim.taxinet.training import train

    _, card = first
    assert card["retraining"]["fine_tuned"] is True  # the paper's way is the default
    parent = load(base).model.cpu()
    ds = Dataset(card["retraining"]["mined"][CONDITIONS[0]]["path"])
    batch = ds[np.arange(len(ds))]
    y = batch.state[:, [0, 2]].astype(np.float64)
    kw = {"arch": "tiny", "epochs": 1, "batch_size": 16, "lr": 1e-7, "progress": False}
    tuned, _ = train(batch.images, y, init=parent, **kw)  # type: ignore[arg-type]
    fresh, _ = train(batch.images, y, **kw)  # type: ignore[arg-type]
    p, t, f = parent.state_dict(), tuned.state_dict(), fresh.state_dict()
    for k in p:
        assert torch.allclose(p[k].float(), t[k].float(), atol=1e-4), k  # a tiny step from the parent
    assert torch.equal(p["out_mean"], t["out_mean"]) and torch.equal(p["in_std"], t["in_std"])
    weights = [k for k in p if p[k].dtype.is_floating_point and p[k].ndim > 1]
    assert max(float((p[k] - f[k]).abs().max()) for k in weights) > 0.05  # fresh weights are elsewhere


def test_the_closed_loop_comparison_flies_every_controller_from_the_same_starts(
    tiny_controller: Path,
) -> None:
    from safety.retrain_eval import closed_loop_comparison

    flown = closed_loop_comparison(
        [tiny_controller, tiny_controller], ("KMWH", "KATL"), ("morning-clear",), 3, seed=0, horizon=1.0
    )
    assert list(flown) == [("KMWH", "morning-clear"), ("KATL", "morning-clear")]
    for a, b in flown.values():
        np.testing.assert_array_equal(a.states, b.states)  # one controller twice: the same paths
    again = closed_loop_comparison([tiny_controller], ("KMWH",), ("morning-clear",), 3, seed=0, horizon=1.0)
    other = closed_loop_comparison([tiny_controller], ("KMWH",), ("morning-clear",), 3, seed=1, horizon=1.0)
    first = flown[("KMWH", "morning-clear")][0].states[:, 0]
    np.testing.assert_array_equal(again[("KMWH", "morning-clear")][0].states[:, 0], first)
    assert not np.allclose(
        other[("KMWH", "morning-clear")][0].states[:, 0], first
    )  # the seed moves the starts


class _Zero:
    """An estimator that always answers (0, 0): its |CTE error| is the mean |px| of the frames it is shown."""

    def estimate(self, images: np.ndarray) -> np.ndarray:
        return np.zeros((len(images), 2))


def test_prediction_error_is_measured_on_the_frames_of_the_true_state_paths(tiny_controller: Path) -> None:
    from airsim.loop import rollout
    from airsim.taxinet import TrueStateController
    from safety.retrain_eval import common_frame_errors, trajectory_starts

    net = load(tiny_controller)
    out = common_frame_errors([net, _Zero(), net], ("KMWH",), ("morning-clear",), 4, seed=2, horizon=1.0)
    fe = out[("KMWH", "morning-clear")]
    # the frames are those along the true-state controller's paths from the shared starts, whatever the network
    starts = trajectory_starts("KMWH", 4, np.random.default_rng(2 + 11))
    truth = rollout.run(TrueStateController(), "KMWH", "morning-clear", starts, horizon=1.0)
    seen = np.isfinite(truth.controls)  # (4, T): the steps the controller was asked
    assert fe.frames == int(seen.sum()) > 0 and fe.true_state_failed == int(truth.failed.sum())
    assert fe.cte_m[1] == pytest.approx(float(np.abs(truth.states[..., 0][seen]).mean()))
    assert fe.he_deg[1] == pytest.approx(float(np.abs(truth.states[..., 2][seen]).mean()))
    assert fe.cte_m[0] == fe.cte_m[2] > 0  # one network twice: the same frames, the same error
