"""Conditions as a continuum: the seeded Sobol design, its text form, and a tube that answers between conditions."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import airsim
from airsim.world.conditions import ConditionError
from reachability import ConditionTable, Domain, Tube
from reachability.condition_design import ConditionRange, parse_range
from reachability.references.nearest_condition import NearestCondition
from reachability.sets import ReachableSet
from reachability.value_net import Architecture, Normalisation, ValueNet


def test_design_is_seeded_inside_the_box_and_names_its_points() -> None:
    r = parse_range("hour=17-21,cloud=0.2-0.8,n=16,seed=3")
    assert r == ConditionRange((17.0, 21.0), (0.2, 0.8), 16, 3) and parse_range(r.text()) == r
    pts = r.points()
    assert pts.shape == (16, 2) and np.array_equal(pts, r.points())  # the seed fixes the design
    assert (pts[:, 0] >= 17).all() and (pts[:, 0] <= 21).all() and (pts[:, 1] >= 0.2).all()
    assert not np.array_equal(pts, parse_range("hour=17-21,cloud=0.2-0.8,n=16,seed=4").points())
    # low discrepancy: every quarter of the hour range holds a quarter of the points
    assert np.histogram(pts[:, 0], bins=4, range=(17, 21))[0].tolist() == [4, 4, 4, 4]
    names = r.names()
    assert len(set(names)) == 16
    np.testing.assert_allclose([airsim.condition(n).vector() for n in names], pts, atol=1e-5)
    assert parse_range({"hours": [6, 22], "clouds": [0, 1], "n": 4}) == ConditionRange((6, 22), (0, 1), 4, 0)


def test_a_focus_band_adds_its_points_at_the_hours_it_names_and_keeps_the_box() -> None:
    base = parse_range("hour=6-22,cloud=0-1,n=16,seed=0")
    r = parse_range("hour=6-22,cloud=0-1,n=16,seed=0,focus=17-20,focus_n=16")
    assert parse_range(r.text()) == r and ConditionRange.from_json(r.to_json()) == r
    assert r.size == 32 and r.box == base.box  # the NRT still normalises over the whole day
    pts = r.points()
    assert np.array_equal(pts[:16], base.points())  # the box's points are the plain design's
    assert ((pts[16:, 0] >= 17) & (pts[16:, 0] <= 20)).all()
    assert (np.histogram(pts[:, 0], bins=[6, 17, 20, 22])[0] > np.array([0, 16, 0])).all()
    assert len(r.names()) == 32
    assert "focus_n" not in base.to_json()  # a plain design's JSON is as before (its caches hold)


@pytest.mark.parametrize(
    "text",
    [
        "hour=21-17",
        "hour=x",
        "hour=6-22,cloud=0-2",
        "cloud=0-1",
        "hour=6,n=0,sun=1",
        "hour=6-22,focus=5-8,focus_n=4",
        "hour=6-22,focus=17-20",
    ],
)
def test_bad_range_is_one_line_naming_the_form(text: str) -> None:
    with pytest.raises(ConditionError, match="hour=H0-H1,cloud=C0-C1,n=N,seed=S") as err:
        parse_range(text)
    assert "\n" not in str(err.value)


def _tube(names: list[str], box: tuple[tuple[float, float], ...] | None) -> Tube:
    domain = Domain.of_runway("KMWH")
    table = ConditionTable.of(names)
    torch.manual_seed(0)
    net = ValueNet(Architecture(hidden=16, layers=2), Normalisation.of(domain, table, box))
    card = {"condition_range": [list(b) for b in box]} if box else {}
    return Tube(net, domain, table, card)


def test_a_range_tube_answers_between_its_conditions_and_a_preset_one_refuses() -> None:
    x = np.array([[2.0, 150.0, 10.0], [-9.0, 120.0, -25.0]])
    r = ConditionRange((17.0, 21.0), (0.0, 1.0), 4)
    tube = _tube(r.names(), r.box)
    assert tube.continuous and tube.condition_box() == ((17.0, 21.0), (0.0, 1.0))
    v = tube.value(x, "hour=18.6,cloud=0.4")
    assert np.array_equal(v, tube.value(x, airsim.Condition(sun_hour=18.6, cloud_cover=0.4)))
    assert np.array_equal(v, tube.value(x, [18.6, 0.4]))
    assert tube.model.norm.param_mid == pytest.approx((19.0, 0.5))  # over the box, not the design's extremes
    with pytest.raises(ValueError, match=r"inside its condition box \(sun_hour 17-21, cloud_cover 0-1\)"):
        tube.value(x, "hour=12,cloud=0.4")
    with pytest.raises(ConditionError, match="must be a preset or 'hour=H,cloud=C'") as err:
        tube.value(x, "hour=dusk,cloud=0.4")
    assert "\n" not in str(err.value)
    preset = _tube(["morning-clear", "night-overcast"], None)
    with pytest.raises(ValueError, match="one of this tube's conditions"):
        preset.value(x, "hour=18.6,cloud=0.4")
    # a preset tube's own conditions answer as before; `anywhere` opts in to its interpolation
    np.testing.assert_array_equal(
        preset.anywhere().value(x, "morning-clear"), preset.value(x, "morning-clear")
    )
    assert preset.anywhere().value(x, "hour=18.6,cloud=0.4").shape == (2,)


class _Rows(ReachableSet):
    """V = the row index + 1 everywhere: a reference whose blends are read off."""

    def __init__(self, names: list[str]) -> None:
        self.domain, self.table = Domain.of_runway("KMWH"), ConditionTable.of(names)

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        return np.full(len(states), row + 1.0)


def test_nearest_and_blend_baselines_weigh_the_two_nearest_in_box_units() -> None:
    ref = _Rows(["hour=18,cloud=0", "hour=20,cloud=0", "hour=18,cloud=1"])
    box = ((18.0, 20.0), (0.0, 1.0))
    x = np.array([[0.0, 150.0, 0.0]])
    near, blend = NearestCondition(ref, "nearest", box), NearestCondition(ref, "blend", box)
    assert near.value(x, "hour=19.8,cloud=0.1")[0] == 2.0
    # (18.5, 0): a quarter of the box from row 0, three quarters from row 1 -> 0.75 * 1 + 0.25 * 2
    assert blend.value(x, "hour=18.5,cloud=0")[0] == pytest.approx(1.25)
    assert blend.value(x, "hour=18,cloud=1")[0] == 3.0  # a sampled condition is its own answer
    with pytest.raises(ValueError, match="inside the reference's condition box"):
        blend.value(x, "hour=21,cloud=0")
