"""Counterfactual renders: each removed element changes the image where it is drawn, and only there."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

import airsim
from airsim.infra.errors import InputError

SMALL = (96, 54)
STATE = (2.0, 150.0, 5.0)


@pytest.fixture(scope="module")
def base() -> Iterator[airsim.Sensor]:
    with airsim.Sensor("KMWH", resolution=SMALL) as s:
        yield s


def _changed(base: airsim.Sensor, element: str, cond: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(default render, render without ``element``, changed pixels (H, W)) at STATE under ``cond``."""
    with airsim.Sensor("KMWH", resolution=SMALL, without={element}) as s:
        s.share_exposure(base)
        a, b = base.render(STATE, cond), s.render(STATE, cond)
    return a, b, (a != b).any(axis=2)


def test_no_element_removed_is_the_default_render(base: airsim.Sensor) -> None:
    with airsim.Sensor("KMWH", resolution=SMALL, without=frozenset()) as s:
        for cond in ("morning-clear", "evening-clear", "night-clear"):
            assert np.array_equal(s.render(STATE, cond), base.render(STATE, cond))


def test_without_the_sky_only_the_rows_above_the_ground_change_to_one_grey(base: airsim.Sensor) -> None:
    a, b, diff = _changed(base, "sky", "morning-clear")
    ground = base.finish.sees_ground.any(axis=1)  # (H,) rows that see some ground
    assert diff[~ground].mean() > 0.9 and not diff[ground].any()
    top = b[0].astype(np.float64)  # noise aside, neutral: R = G = B, and no gradient from the top down
    assert abs(top[:, 2].mean() - top[:, 0].mean()) < 2 and abs(b[0].mean() - b[1].mean()) < 2
    assert a[0, :, 2].mean() - a[0, :, 0].mean() > 10  # the morning's sky is blue


def test_without_the_taxi_light_the_night_ground_is_darker_and_the_day_unchanged(base: airsim.Sensor) -> None:
    a, b, diff = _changed(base, "taxi_light", "night-clear")
    assert diff.mean() > 0.2 and a.mean() > b.mean() + 10  # the pool goes, at the same exposure
    _, _, day = _changed(base, "taxi_light", "morning-clear")
    assert not day.any()  # the lamp is off by day


def test_without_the_shadow_the_evening_ground_is_lighter(base: airsim.Sensor) -> None:
    a, b, diff = _changed(base, "shadow", "evening-clear")
    assert diff.mean() > 0.02 and (b[diff].astype(int).sum() > a[diff].astype(int).sum())


def test_an_unknown_element_is_refused_in_one_line() -> None:
    with pytest.raises(InputError, match="unknown scene element 'clouds': choose from side_stripes, "):
        airsim.Sensor("KMWH", resolution=SMALL, without={"clouds"})


@pytest.mark.parametrize(
    ("element", "cond"), [("centreline_paint", "morning-clear"), ("edge_lights", "night-clear")]
)
def test_painted_and_lit_elements_are_left_out_of_the_scene(
    base: airsim.Sensor, element: str, cond: str
) -> None:
    *_, diff = _changed(base, element, cond)
    assert 0 < diff.mean() < 0.1  # a marking or some lights, not the whole image
