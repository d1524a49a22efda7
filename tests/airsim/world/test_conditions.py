"""Conditions: presets as points of (sun hour, cloud cover), parsing, and the lighting they imply."""

from __future__ import annotations

import pytest

import airsim
from airsim.world.conditions import (
    Condition,
    ConditionError,
    condition,
    lighting,
    name_of,
    parse_list,
    sun_position,
)

PRESETS = [f"{t}-{c}" for t in ("morning", "evening", "night") for c in ("clear", "overcast")]


def test_six_presets_named_time_cloud() -> None:
    assert airsim.conditions() == PRESETS


def test_a_preset_is_a_point_of_the_continuous_space() -> None:
    c = condition("evening-overcast")
    assert condition(f"hour={c.sun_hour},cloud={c.cloud_cover}") == c
    assert name_of(c) == "evening-overcast"
    assert name_of(Condition(sun_hour=12.0, cloud_cover=0.5)) == "hour=12,cloud=0.5"


def test_unknown_condition_lists_the_valid_ones() -> None:
    with pytest.raises(
        ConditionError, match="unknown condition 'noon-clear'; valid conditions: morning-clear"
    ):
        condition("noon-clear")
    with pytest.raises(ConditionError, match="hour=H,cloud=C"):
        condition("hour=30,cloud=0")


def test_parse_list_accepts_all_and_rejects_unknown_names() -> None:
    assert parse_list("all") == PRESETS
    assert parse_list("morning-clear, night-overcast") == ["morning-clear", "night-overcast"]
    with pytest.raises(ConditionError):
        parse_list("morning-clear,dusk")


def test_sun_peaks_at_midday_and_sets_in_the_west() -> None:
    elev = {h: sun_position(h)[0] for h in (7.0, 12.5, 18.0, 23.0)}
    assert elev[12.5] == max(elev.values())
    assert elev[23.0] < 0 < elev[18.0] < elev[12.5]
    assert 180 < sun_position(18.0)[1] < 270  # evening sun: from the left and behind
    assert 90 < sun_position(8.0)[1] < 180  # morning sun: from the right and behind


def test_evening_light_is_low_and_warm_night_has_no_sun() -> None:
    evening, morning, night = (
        lighting(condition(n)) for n in ("evening-clear", "morning-clear", "night-clear")
    )
    assert evening.sun_elevation_deg < morning.sun_elevation_deg
    r, g, b = evening.sun_diffuse
    assert r > g > b
    assert night.sun_diffuse == (0.0, 0.0, 0.0) and night.night == 1.0 and night.shadow_alpha == 0.0


def test_overcast_softens_light_and_shadows() -> None:
    clear, overcast = lighting(condition("morning-clear")), lighting(condition("morning-overcast"))
    assert sum(overcast.sun_diffuse) < sum(clear.sun_diffuse)
    assert sum(overcast.ambient) > sum(clear.ambient)
    assert overcast.shadow_alpha < clear.shadow_alpha
    assert overcast.fog_end_m < clear.fog_end_m


def test_condition_strings_carry_lamp_switches_and_round_trip() -> None:
    from airsim.world.conditions import condition, name_of, parse_list

    c = condition("night-clear,taxi=off")
    assert (c.sun_hour, c.cloud_cover, c.taxi, c.landing) == (22.5, 0.0, "off", None)
    assert condition(name_of(c)) == c
    custom = condition("hour=20,cloud=0.5,landing=on")
    assert custom.landing == "on" and condition(name_of(custom)) == custom
    assert custom.vector().tolist() == [20.0, 0.5]  # switches are not tube parameters
    assert parse_list("morning-clear,night-clear,taxi=off,hour=17,cloud=0.2") == [
        "morning-clear",
        "night-clear,taxi=off",
        "hour=17,cloud=0.2",
    ]


@pytest.mark.parametrize("text, word", [("night-clear,taxi=dim", "taxi"), ("night-clear,fog=1", "fog")])
def test_bad_lamp_switches_are_one_line_errors(text: str, word: str) -> None:
    from airsim.world.conditions import ConditionError, condition

    with pytest.raises(ConditionError, match=word) as err:
        condition(text)
    assert "\n" not in str(err.value)
