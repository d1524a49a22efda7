"""The sensor S(x, d) from real renders at small size: geometry, determinism, lighting and features."""

from __future__ import annotations

import numpy as np
import pytest

import airsim
import airsim.camera.scene
from airsim.camera.config import CameraConfig, project
from airsim.world import painter
from tests.conftest import SMALL

CAM = CameraConfig(resolution=SMALL)
AHEAD_M = 34.0  # look-ahead of the geometry checks: the middle of a centreline stripe


def _gray(img: np.ndarray) -> np.ndarray:
    return img.astype(np.float32).mean(axis=2)


def _stripe_state(px: float = 0.0, theta: float = 0.0) -> tuple[tuple[float, float, float], np.ndarray]:
    """A state whose centreline point AHEAD_M ahead lies mid-stripe on KMWH, and that point."""
    y0, y1 = painter.centreline_stripes(airsim.runway("KMWH"))[1]
    y_mid = (y0 + y1) / 2
    return (px, y_mid - AHEAD_M, theta), np.array([[0.0, y_mid, 0.0]])


def _marking_at(img: np.ndarray, col: float, row: float) -> tuple[float, float]:
    """Brightness at (col, row) and of the pavement 8 px to either side."""
    g = _gray(img)
    r, c = round(row), round(col)
    return float(g[r, c - 1 : c + 2].max()), float(
        np.median(np.r_[g[r, c - 12 : c - 7], g[r, c + 8 : c + 13]])
    )


@pytest.mark.parametrize("px", [-4.0, 0.0, 4.0])
def test_centreline_is_rendered_where_the_pinhole_model_puts_it(sensors: dict, px: float) -> None:
    state, point = _stripe_state(px)
    img = sensors["KMWH"].render(state, "morning-clear")
    col, row = project(CAM, state, point)[0]
    on, beside = _marking_at(img, col, row)
    assert on > beside + 12, f"no bright centreline at ({col:.1f}, {row:.1f}) for px={px}"


def test_moving_left_moves_the_centreline_right_and_so_does_turning_left(sensors: dict) -> None:
    cols = {}
    for key, (px, th) in {
        "right": (-3.0, 0.0),
        "centre": (0.0, 0.0),
        "left": (3.0, 0.0),
        "turned": (0.0, 8.0),
    }.items():
        state, point = _stripe_state(px, th)
        cols[key] = project(CAM, state, point)[0, 0]
        on, beside = _marking_at(
            sensors["KMWH"].render(state, "morning-clear"), *project(CAM, state, point)[0]
        )
        assert on > beside + 12, key
    assert cols["right"] < cols["centre"] < cols["left"]
    assert cols["turned"] > cols["centre"]


def test_wing_camera_sees_the_centreline_left_of_centre_and_no_mirror_image(sensors: dict) -> None:
    state, point = _stripe_state(0.0)
    assert project(CAM, state, point)[0, 0] < SMALL[0] / 2
    s = sensors["KMWH"]
    left = s.render((4.0, 150.0, 0.0), "morning-clear").astype(np.float32)
    right = s.render((-4.0, 150.0, 0.0), "morning-clear").astype(np.float32)
    assert np.abs(left - right[:, ::-1]).mean() > 15.0


def test_same_state_and_condition_give_identical_pixels_across_sensors(sensors: dict) -> None:
    state = (2.5, 170.0, -7.0)
    a = sensors["KMWH"].render(state, "evening-clear").copy()
    sensors["KMWH"].render((0.0, 120.0, 0.0), "night-overcast")  # change condition and pose in between
    b = sensors["KMWH"].render(state, "evening-clear")
    with airsim.Sensor("KMWH", resolution=SMALL) as fresh:
        c = fresh.render(state, "evening-clear")
    assert np.array_equal(a, b) and np.array_equal(a, c)


def test_render_batch_equals_single_renders(sensors: dict) -> None:
    states = np.array([[0.0, 110.0, 0.0], [5.0, 200.0, 12.0], [-9.0, 140.0, -25.0]])
    batch = sensors["KMWH"].render_batch(states, "morning-overcast")
    singles = np.stack([sensors["KMWH"].render(s, "morning-overcast") for s in states])
    assert batch.shape == (3, SMALL[1], SMALL[0], 3) and batch.dtype == np.uint8
    assert np.array_equal(batch, singles)


def test_night_is_darker_than_morning_and_shows_the_lights(linear_sensors: dict) -> None:
    s = linear_sensors["KMWH"]
    day = s.render((0.0, 150.0, 0.0), "morning-clear").astype(np.float32)
    night = s.render((0.0, 150.0, 0.0), "night-clear").astype(np.float32)
    assert night.mean() < 0.3 * day.mean()
    assert (night.max(axis=2) > 180).sum() >= 3  # glowing runway lights


def _ground_contrast(img: np.ndarray) -> float:
    g = _gray(img)
    return float(g[int(0.45 * g.shape[0]) :].std())  # below the horizon


@pytest.mark.parametrize("time", ["morning", "evening"])
def test_overcast_has_less_contrast_than_clear(linear_sensors: dict, time: str) -> None:
    s = linear_sensors["KSFO"]
    states = [(0.0, 130.0, 0.0), (-5.0, 200.0, 10.0)]
    clear = np.mean([_ground_contrast(s.render(x, f"{time}-clear")) for x in states])
    overcast = np.mean([_ground_contrast(s.render(x, f"{time}-overcast")) for x in states])
    assert overcast < 0.85 * clear


def _shadow_darkening(s: airsim.Sensor, cond: str, state: tuple[float, float, float]) -> float:
    """Mean brightness lost in the lower half of the image when the aircraft's shadow is drawn."""
    with_shadow = s.render(state, cond).astype(np.float32)
    for g in airsim.camera.scene.SHADOW_GROUPS:
        s._option.geomgroup[g] = False  # noqa: SLF001 (test-only: hide the shadow)
    s.renderer.update_scene(s.data, camera=s._cam, scene_option=s._option)  # noqa: SLF001
    without = s.renderer.render()
    s._finish(without)  # noqa: SLF001
    without = without.astype(np.float32)
    s._condition = None  # noqa: SLF001 (re-apply the condition, shadow group included, next time)
    h = with_shadow.shape[0]
    return float((without - with_shadow)[h // 2 :].mean())


def test_evening_shows_the_aircrafts_shadow_in_view(sensors: dict) -> None:
    s = sensors["KMWH"]
    state = (0.0, 150.0, 0.0)
    evening = _shadow_darkening(s, "evening-clear", state)
    morning = _shadow_darkening(s, "morning-clear", state)
    assert evening > 3.0 and evening > 3 * max(morning, 0.1)


def _yellow_pixels(img: np.ndarray) -> int:
    r, g, b = (img[..., i].astype(np.int32) for i in range(3))
    return int(((r > 110) & (g > 75) & (b < 0.55 * g) & (r - b > 60)).sum())


DOMAIN_STATES = [
    (f, py, th) for f in (-1.0, 0.0, 1.0) for py in (100.0, 160.0, 230.0) for th in (-25.0, 0.0, 25.0)
]


@pytest.mark.parametrize("name", airsim.runways())
def test_every_runway_renders_under_every_condition(sensors: dict, name: str) -> None:
    s = sensors[name]
    for cond in airsim.conditions():
        img = s.render((0.0, 150.0, 0.0), cond)
        assert img.shape == (SMALL[1], SMALL[0], 3) and img.std() > 1.0, cond


@pytest.mark.parametrize("name", airsim.runways())
def test_each_runway_shows_its_distinctive_features_somewhere_in_its_domain(sensors: dict, name: str) -> None:
    spec, s = airsim.runway(name), sensors[name]
    X = spec.domain_half_width_m
    imgs = [s.render((f * X, py, th), "morning-clear") for f, py, th in DOMAIN_STATES]
    yellow = max(_yellow_pixels(i) for i in imgs)
    has_yellow = bool(spec.surroundings.yellow_lines) or any(
        t.centreline == "yellow" for t in spec.surroundings.taxiways
    )
    if has_yellow:
        assert yellow >= 15, f"{name}: its yellow lines never come into view"
    else:
        assert yellow < 5, f"{name}: yellow where the spec has none"


def test_concrete_runways_render_brighter_than_asphalt(linear_sensors: dict) -> None:
    def pavement(name: str) -> float:
        img = linear_sensors[name].render((0.0, 150.0, 0.0), "morning-overcast")
        col, row = project(CAM, (0.0, 150.0, 0.0), np.array([[5.5, 200.0, 0.0]]))[0]
        return float(np.median(_gray(img)[int(row) - 2 : int(row) + 3, int(col) - 4 : int(col) + 5]))

    concrete = [n for n in airsim.runways() if airsim.runway(n).pavement.kind == "concrete"]
    asphalt = [n for n in airsim.runways() if airsim.runway(n).pavement.kind == "asphalt"]
    assert min(pavement(n) for n in concrete) > max(pavement(n) for n in asphalt) + 20


def test_rendering_off_the_runway_works(sensors: dict) -> None:
    img = sensors["KMWH"].render((40.0, 600.0, 80.0), "morning-clear")
    assert img.std() > 1.0


@pytest.mark.parametrize(
    ("states", "message"),
    [
        (np.zeros((2, 2)), r"shape \(N, 3\); got shape \(2, 2\)"),
        (np.array([[0.0, np.nan, 0.0]]), r"finite; rows \[0\]"),
    ],
)
def test_bad_states_are_one_line_errors(sensors: dict, states: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        sensors["KMWH"].render_batch(states, "morning-clear")


def test_unknown_condition_and_oversized_resolution_are_refused(sensors: dict) -> None:
    with pytest.raises(airsim.world.conditions.ConditionError, match="valid conditions"):
        sensors["KMWH"].render((0.0, 150.0, 0.0), "dusk")
    with pytest.raises(ValueError, match=r"both sides in \[8, 4096\] px; got 5000x200"):
        airsim.Sensor("KMWH", resolution=(5000, 200))
