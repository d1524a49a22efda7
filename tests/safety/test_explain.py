"""Attribution by counterfactual renders: the one removal that saves a start is found, and only it."""

from __future__ import annotations

import numpy as np
import pytest

from airsim.infra.errors import InputError
from safety.explain import Attribution, StartExplanation, changed, explain, outline
from tests.safety.sky_fooled import SkyFooled

TINY = (64, 36)


def test_the_sky_explains_the_failure_of_a_policy_the_sky_fools() -> None:
    starts = [(0.0, 150.0, 0.0), (-3.0, 120.0, 5.0)]
    att = explain(
        SkyFooled(), "KMWH", "morning-clear", starts, remove=("shadow", "sky"), horizon_s=6.0, resolution=TINY
    )
    assert [s.failed for s in att.starts] == [True, True]
    assert [s.saved_by for s in att.starts] == [("sky",), ("sky",)]
    assert att.counts() == {"shadow": 0, "sky": 2, "unexplained": 0}
    assert att.shares()["sky"] == 1.0
    assert all(s.error_step == 0 for s in att.starts)  # the 30 m bias is there from the first frame
    (f, _) = att.frames
    assert f.element == "sky" and f.step == 0 and f.mask.shape == TINY[::-1]
    sky_rows = f.mask.any(axis=1)
    assert sky_rows[0] and not sky_rows[-1]  # the changed region is the top of the image, never the ground


def test_a_start_that_does_not_fail_is_not_counted() -> None:
    att = explain(
        SkyFooled(),
        "KMWH",
        "morning-clear",
        [(0.0, 150.0, 0.0)],
        remove=("sky",),
        horizon_s=0.3,
        resolution=TINY,
    )
    (s,) = att.starts
    assert not s.failed and s.saved_by == () and att.failures == []
    assert s.error_state is None and s.error_estimate is None  # no frame where the estimate went wrong
    assert att.counts() == {"sky": 0, "unexplained": 0} and np.isnan(att.shares()["sky"])


def test_a_failure_no_removal_saves_is_unexplained_and_several_savers_count_for_each() -> None:
    saved_by_two = StartExplanation((0.0, 150.0, 0.0), True, {"shadow": False, "sky": False}, 3)
    by_none = StartExplanation((1.0, 150.0, 0.0), True, {"shadow": True, "sky": True}, None)
    att = Attribution("KMWH", "night-clear", ("shadow", "sky"), [saved_by_two, by_none], 10.0, TINY)
    assert att.counts() == {"shadow": 1, "sky": 1, "unexplained": 1}
    assert att.to_json()["starts"][0]["saved_by"] == ["shadow", "sky"]


def test_the_outline_is_drawn_around_the_changed_region_only() -> None:
    a = np.zeros((20, 30, 3), np.uint8)
    b = a.copy()
    b[5:10, 10:20] = 100
    mask = changed(a, b)
    assert mask.sum() == 50
    drawn = (outline(a, mask) != a).any(axis=2)
    assert drawn.any() and not drawn[:3].any() and not drawn[:, :8].any()


def test_unknown_elements_and_bad_errors_are_refused_in_one_line() -> None:
    with pytest.raises(InputError, match="unknown scene element 'clouds': choose from side_stripes"):
        explain(SkyFooled(), "KMWH", "morning-clear", [(0.0, 150.0, 0.0)], remove=("clouds",))
    with pytest.raises(InputError, match="`error_m` must be > 0"):
        explain(SkyFooled(), "KMWH", "morning-clear", [(0.0, 150.0, 0.0)], error_m=0.0)


def test_a_failure_no_single_removal_saves_is_rerun_with_groups_and_only_those_with_the_sky_save_it() -> None:
    att = explain(
        SkyFooled(),
        "KMWH",
        "morning-clear",
        [(0.0, 150.0, 0.0)],
        remove=("shadow",),
        horizon_s=6.0,
        resolution=TINY,
    )
    (s,) = att.starts
    assert s.failed and s.saved_by == ()  # the shadow alone is not what fools it
    assert set(s.saved_by_group) == {
        "shadow_and_sky",
        "everything",
    }  # every group holding the sky, and only those
    assert att.group_counts() == {
        "all_lights": 0,
        "all_markings": 0,
        "everything": 1,
        "shadow_and_sky": 1,
        "unexplained": 0,
    }
    assert att.to_json()["starts"][0]["saved_by_group"] == list(s.saved_by_group)
    none = explain(
        SkyFooled(), "KMWH", "morning-clear", [(0.0, 150.0, 0.0)], remove=("shadow",), horizon_s=6.0,
        resolution=TINY, groups={},
    )  # fmt: skip
    assert none.starts[0].failed_without_group == {} and none.group_counts() == {"unexplained": 1}
