"""FD labels come from the tube of each row's own runway and condition: a mix-up of either must fail.

The true-state tubes of the other tests ignore the condition, so a label taken under the wrong
condition would pass them. Here each runway's tube is a hand-set ``ValueNet`` whose value at
the horizon is ``V = l(x) - k B = (1 - k) B - |px|`` with a shift ``k`` per runway and condition
(``SHIFT``): k = 0 puts only the failure set |px| >= B in the tube, k = 0.5 also |px| >= B / 2,
k = 2 every state. No two (runway, condition) pairs that a swap of the condition, of the
runway or of both could confuse share a shift, and KMWH's tube lists its conditions in another
order than the dataset. KMWH and KSFO share one domain, so a runway mix-up shows in the
labels, not as a domain error.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
from reachability import ConditionTable, Domain, Tube
from reachability.value_net import Architecture, Normalisation, SineLayer, ValueNet
from safety.detector.data import (
    DetectorData,
    DetectorDataConfig,
    SplitSpec,
    build_detector_data,
    label_rows,
    load_tubes,
)
from tests.safety.conftest import SMALL_DATA

RUNWAYS = ("KMWH", "KSFO")  # B = 10 m, X = 15 m on both
CONDITIONS = ("morning-clear", "night-overcast")  # the dataset's order
SHIFT = {  # k of V = l - k B at the horizon, by runway and condition
    "KMWH": {"morning-clear": 0.0, "night-overcast": 2.0},
    "KSFO": {"morning-clear": 0.5, "night-overcast": 0.0},
}
TABLE_ORDER = {"KMWH": CONDITIONS[::-1], "KSFO": CONDITIONS}  # KMWH's tube lists them reversed

Shift = Callable[[str, str], float]  # (runway, condition) -> k


def _shift_tube(runway: str, names: tuple[str, str], shift: dict[str, float]) -> Tube:
    """The tube of ``V(x, d, t) = l(x) - (t / T) k(d) B`` over the two conditions ``names``.

    One sine unit reads the normalised sun hour z = +-1 of the condition, ``h = sin(pi/2 z) = z``,
    and the linear output ``NN = a h + c`` is solved for ``NN(d) = -k(d)``.
    """
    domain, table = Domain.of_runway(runway), ConditionTable.of(list(names))
    norm = Normalisation.of(domain, table)
    net = ValueNet(Architecture(hidden=1, layers=1), norm)
    z0, z1 = ((table.params[:, 0] - norm.param_mid[0]) / norm.param_half[0]).tolist()  # -1, +1 or +1, -1
    n0, n1 = -shift[names[0]], -shift[names[1]]
    a = (n1 - n0) / (z1 - z0)
    sun = 4  # input column of the sun hour in ValueNet.inputs
    first = net.hidden[0]
    assert isinstance(first, SineLayer)
    with torch.no_grad():
        first.linear.weight.zero_()
        first.linear.bias.zero_()
        first.linear.weight[0, sun] = (math.pi / 2) / net.arch.omega0
        net.out.weight.fill_(a)
        net.out.bias.fill_(n0 - a * z0)
    return Tube(net, domain, table)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Dataset:
    """20 uniform states per runway on KMWH and KSFO under both conditions: 80 renders at 32x18."""
    out = tmp_path_factory.mktemp("fd-labels") / "data"
    cfg = DatasetConfig(
        runways=RUNWAYS, conditions=CONDITIONS, states=StatesSpec(n=20), resolution=(32, 18), seed=0
    )
    render_dataset(cfg, out, workers=0, progress=False)
    return Dataset(out)


@pytest.fixture(scope="module")
def tube_paths(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("shift-tubes")
    return [_shift_tube(r, TABLE_ORDER[r], SHIFT[r]).save(root / r) for r in RUNWAYS]


def _expected(ds: Dataset, shift: Shift) -> np.ndarray:
    """Labels (N,) bool by hand: ``V = (1 - k) B - |px| <= 0`` with k = ``shift(runway, condition)`` of each row."""
    out = np.empty(len(ds), bool)
    for i in range(len(ds)):
        runway, cond = ds.runways[ds.runway_index[i]], ds.conditions[ds.condition_index[i]]
        B = Domain.of_runway(runway).half_width_m
        out[i] = abs(float(ds.state[i, 0])) >= (1.0 - shift(runway, cond)) * B
    return out


def _own(runway: str, condition: str) -> float:
    return SHIFT[runway][condition]


def _other(pair: tuple[str, str], name: str) -> str:
    return pair[1 - pair.index(name)]


MIX_UPS: dict[str, Shift] = {
    "condition": lambda r, c: SHIFT[r][_other(CONDITIONS, c)],
    "runway": lambda r, c: SHIFT[_other(RUNWAYS, r)][c],
    "transposed": lambda r, c: SHIFT[RUNWAYS[CONDITIONS.index(c)]][CONDITIONS[RUNWAYS.index(r)]],
}


def test_each_row_is_labelled_by_its_own_runway_and_condition(
    tiny_dataset: Dataset, tube_paths: list[Path]
) -> None:
    """Labels and values equal the hand-computed verdict of each row's own (runway, condition) tube."""
    tubes = load_tubes(tube_paths)
    values, labels = label_rows(tiny_dataset, tubes)
    np.testing.assert_array_equal(labels.astype(bool), _expected(tiny_dataset, _own))
    for ri, r in enumerate(tiny_dataset.runways):
        for ci, c in enumerate(tiny_dataset.conditions):
            rows = np.flatnonzero((tiny_dataset.runway_index == ri) & (tiny_dataset.condition_index == ci))
            want = tubes[r][0].value(tiny_dataset.state[rows].astype(np.float64), c)
            np.testing.assert_allclose(values[rows], want, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("mix_up", list(MIX_UPS))
def test_a_mix_up_would_change_many_labels(tiny_dataset: Dataset, mix_up: str) -> None:
    """Labels under a swapped condition, runway or both differ on >= 10 % of rows: the test above has teeth."""
    assert (tiny_dataset.runways, tiny_dataset.conditions) == (list(RUNWAYS), list(CONDITIONS))
    right = _expected(tiny_dataset, _own)
    assert 0.2 < right.mean() < 0.8  # both labels present
    assert (right != _expected(tiny_dataset, MIX_UPS[mix_up])).mean() >= 0.1


def _state_keys(ds: Dataset) -> np.ndarray:
    """(runway index, px, py, theta) of every row (N, 4): equal rows are one state rendered twice."""
    return np.column_stack([ds.runway_index.astype(np.float64), ds.state.astype(np.float64)])


def test_each_calibration_state_is_drawn_under_one_condition_and_only_its_failures_are_rendered(
    fd_data: DetectorData,
) -> None:
    """Calibration rows are exchangeable (no state repeats across conditions, as the training split's do), and
    the split renders only what calibration reads: its on-runway failures, each with its drawn label and value."""
    tr, ca = fd_data.split("train").dataset, fd_data.split("calib")
    assert len(np.unique(_state_keys(tr), axis=0)) == len(tr) // len(
        tr.conditions
    )  # shared across conditions
    assert len(np.unique(_state_keys(ca.dataset), axis=0)) == len(ca.dataset)  # every state once
    n = fd_data.manifest["config"]["calib"]["n"]
    counts = fd_data.manifest["counts"]["calib"]
    labels = np.load(fd_data.path / "labels.npz")
    drawn = labels["calib_drawn_label"]
    assert len(drawn) == counts["drawn_rows"] == n * len(ca.dataset.conditions)  # n fresh states each
    assert len(ca.dataset) == counts["rows"] == counts["on_runway_failures"] < len(drawn) // 2
    assert (ca.labels == 1).all() and ca.on_runway.all() and len(ca.failures()) == len(ca.dataset)
    assert np.isin(ca.values, labels["calib_drawn_value"]).all() and (ca.values <= 0).all()


def test_held_out_calibration_failures_share_no_state_with_the_calibration_set(fd_data: DetectorData) -> None:
    """A quarter of the calibration states is kept out: their failures test the guarantee, apart in states."""
    ca = fd_data.split("calib")
    cal, held = fd_data.calibration_rows()
    assert len(cal) and len(held) and len(cal) + len(held) == len(ca.failures())
    keys = _state_keys(ca.dataset)
    assert not {tuple(k) for k in keys[cal]} & {tuple(k) for k in keys[held]}
    assert 0.1 < len(held) / (len(cal) + len(held)) < 0.4  # about the 25% share of the states


def test_labels_are_tube_membership_of_each_rows_state_and_condition(
    fd_data: DetectorData, tube_dir: Path
) -> None:
    tube = Tube.load(tube_dir)
    for name in ("train", "calib", "test"):
        sp = fd_data.split(name)
        for _, cond, rows in sp.groups():
            want = tube.contains(sp.dataset.state[rows].astype(np.float64), cond)
            assert (sp.labels[rows] == want).all()
        drawn = np.load(fd_data.path / "labels.npz")[f"{name}_drawn_label"] if name == "calib" else sp.labels
        assert fd_data.manifest["counts"][name]["failures"] == int(drawn.sum())
        assert 0 < drawn.mean() < 1  # both classes present (the calib split renders its failures alone)


def test_on_runway_rows_and_failures_follow_the_runway_edge(fd_data: DetectorData) -> None:
    te = fd_data.split("test")
    B = 10.0  # KMWH
    on = te.on_runway
    assert np.array_equal(on, np.abs(te.dataset.state[:, 0]) < B) and 0 < on.mean() < 1
    assert all(on[rows].all() for _, _, rows in te.groups())
    assert sum(len(rows) for _, _, rows in te.groups(on_runway=False)) == len(te.labels)
    assert np.array_equal(te.failures(), np.flatnonzero((te.labels == 1) & on))
    counts = fd_data.manifest["counts"]["test"]
    assert counts["on_runway_rows"] == on.sum() and counts["on_runway_failures"] == len(te.failures())


def test_a_split_needing_a_condition_the_tube_lacks_is_one_clear_error(
    tube_dir: Path, tmp_path: Path
) -> None:
    cfg = SMALL_DATA.model_copy(
        update={"test": SplitSpec(runways=("KMWH",), conditions=("evening-clear",), n=10)}
    )
    with pytest.raises(ValueError, match="needs condition 'evening-clear' on KMWH; its tube has"):
        build_detector_data([tube_dir], tmp_path / "d", cfg, workers=0, progress=False)
    cfg = DetectorDataConfig()  # the paper's split needs KATL and PAEI tubes too
    with pytest.raises(ValueError, match="needs a tube of runway KATL"):
        build_detector_data([tube_dir], tmp_path / "d", cfg, workers=0, progress=False)
    assert not (tmp_path / "d").exists()  # nothing rendered before the check


def test_a_tube_over_the_day_labels_rows_at_an_hour_it_never_sampled(tmp_path: Path) -> None:
    """A continuous tube (trained on a design over 6-22 h) answers at 14 h, where its shift is halfway: k = 0.5."""
    from safety.detector.data import check_coverage

    names = ("hour=6,cloud=0", "hour=22,cloud=0")
    tube = _shift_tube("KMWH", names, {names[0]: 0.0, names[1]: 1.0})
    tube = Tube(tube.model, tube.domain, tube.table, {"condition_range": [[6.0, 22.0], [0.0, 0.0]]})
    path = tube.save(tmp_path / "day-tube")
    cfg = DatasetConfig(
        runways=("KMWH",),
        conditions=("hour=14,cloud=0",),
        states=StatesSpec(n=20),
        resolution=(32, 18),
        seed=0,
    )
    render_dataset(cfg, tmp_path / "data", workers=0, progress=False)
    ds = Dataset(tmp_path / "data")
    _, labels = label_rows(ds, load_tubes([path]))
    np.testing.assert_array_equal(labels.astype(bool), np.abs(ds.state[:, 0]) >= 5.0)  # |px| >= B / 2
    assert 0 < labels.sum() < len(labels)
    at = {
        s: SplitSpec(runways=("KMWH",), conditions=("hour=14,cloud=0",), n=10)
        for s in ("train", "calib", "test")
    }
    check_coverage(DetectorDataConfig(**at), load_tubes([path]))  # inside the box: answered
    late = {**at, "test": SplitSpec(runways=("KMWH",), conditions=("hour=23,cloud=0",), n=10)}
    with pytest.raises(
        ValueError, match=r"needs condition 'hour=23,cloud=0' on KMWH: .*inside its condition box"
    ) as err:
        check_coverage(DetectorDataConfig(**late), load_tubes([path]))
    assert "\n" not in str(err.value)
