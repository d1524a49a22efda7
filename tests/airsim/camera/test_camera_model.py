"""The camera model from real renders: aircraft lamps, auto exposure, noise, the fixed look, bad settings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

import airsim
from airsim.camera.aircraft_lights import AircraftLights, Lamp
from airsim.camera.config import CameraConfig, project
from airsim.camera.imaging import Imaging
from airsim.datasets import DatasetConfig
from tests.cli_run import cli

FIXTURE = Path(__file__).parents[1] / "data" / "fixed_look_64x36.npz"
FIXTURE_STATES = np.array([[0, 150, 0], [5, 120, 10], [-8, 200, -20], [2.5, 110, 25]], float)
TINY = (64, 36)
SIZE = (180, 100)
EXPOSURE_FACTOR = 1.3  # the README's: auto exposure brings evening-overcast within this of morning-clear


def _camera(**imaging: object) -> CameraConfig:
    return CameraConfig(resolution=SIZE, imaging=Imaging(**imaging))  # type: ignore[arg-type]


def _luma_at(
    img: np.ndarray, camera: CameraConfig, state: tuple[float, float, float], xy: tuple[float, float]
) -> float:
    """Mean brightness of a 3x3 patch around the pixel that sees the ground point ``xy`` (world frame)."""
    c, r = np.round(project(camera, state, np.array([[xy[0], xy[1], 0.0]]))[0]).astype(int)
    h, w = img.shape[:2]
    assert 1 <= c < w - 1 and 1 <= r < h - 1, f"the point {xy} is out of view at {state}"
    return float(img[r - 1 : r + 2, c - 1 : c + 2].astype(np.float32).mean())


def test_fixed_exposure_without_lamps_or_noise_renders_the_old_look() -> None:
    old = np.load(FIXTURE)
    camera = CameraConfig(
        resolution=TINY, imaging=Imaging(exposure="fixed", noise=0), lights=AircraftLights(taxi="off")
    )
    with airsim.Sensor("KMWH", camera=camera) as s:
        for cond in airsim.conditions():
            new = s.render_batch(FIXTURE_STATES, cond).astype(int)
            diff = np.abs(new - old[cond])
            assert diff.max() <= 2 and diff.mean() < 0.05, cond


def test_noise_is_reproducible_pixel_for_pixel_and_seeded() -> None:
    state, cond = (1.5, 140.0, 5.0), "evening-overcast"
    with (
        airsim.Sensor("KMWH", camera=_camera(), seed=3) as a,
        airsim.Sensor("KMWH", camera=_camera(), seed=3) as b,
    ):
        first = a.render(state, cond)
        a.render((0.0, 200.0, -10.0), "night-clear")  # history must not matter
        assert np.array_equal(a.render(state, cond), first)
        assert np.array_equal(b.render(state, cond), first)
        assert np.array_equal(a.render_batch([state, state], cond)[1], first)
        other_state = a.render((1.5, 140.0, 5.01), cond)
    with airsim.Sensor("KMWH", camera=_camera(), seed=4) as c:
        other_seed = c.render(state, cond)
    with airsim.Sensor("KMWH", camera=_camera(noise=0)) as clean:
        quiet = clean.render(state, cond).astype(np.float32)
    noise = first.astype(np.float32) - quiet
    assert 0.8 < noise.std() < 6.0  # about sqrt(1.5^2 g + (0.8 g)^2) levels at this gain
    assert not np.array_equal(other_seed, first)
    assert np.abs(other_state.astype(np.float32) - first).mean() > 0.5  # another state, another draw


def test_lit_pool_turns_with_theta_and_moves_with_px_at_night() -> None:
    camera = _camera(noise=0)
    ahead = (3.0, 175.0)  # a ground point 3 m right of the centreline, 25 m ahead of (0, 150)
    with airsim.Sensor("KMWH", camera=camera) as s:

        def luma(state: tuple[float, float, float]) -> float:
            return _luma_at(s.render(state, "night-clear"), camera, state, ahead)

        straight = luma((0.0, 150.0, 0.0))
        turned = luma((0.0, 150.0, 25.0))  # the beam swings left, away from the point
        moved = luma((10.0, 150.0, 0.0))  # 10 m left: the point is now 13 m off the beam
        behind = luma((-3.0, 150.0, 0.0))  # right behind the point: it is on the beam's axis
        assert s.lamp_levels["taxi"] == 1.0
    assert straight > 1.5 * turned
    assert straight > 1.5 * moved
    assert behind >= straight - 3
    with airsim.Sensor("KMWH", camera=camera) as s:  # the lamp off from the condition string
        s.render((0.0, 150.0, 0.0), "night-clear")
        lit_gain = s.gain
        s.render((0.0, 150.0, 0.0), "night-clear,taxi=off")
        assert s.lamp_levels["taxi"] == 0.0
        assert s.gain > 2 * lit_gain  # without its lamp the camera turns its gain up


def test_auto_exposure_brings_a_dim_evening_near_the_morning() -> None:
    states = [(0.0, 150.0, 0.0), (-4.0, 190.0, 10.0), (5.0, 120.0, -8.0)]
    means: dict[str, dict[str, float]] = {}
    for mode in ("auto", "fixed"):
        with airsim.Sensor("KMWH", camera=_camera(exposure=mode, noise=0)) as s:
            means[mode] = {
                c: float(s.render_batch(states, c).mean()) for c in ("morning-clear", "evening-overcast")
            }
    fixed, auto = means["fixed"], means["auto"]
    assert fixed["morning-clear"] > 1.5 * fixed["evening-overcast"]  # today's dim evening
    ratio = auto["morning-clear"] / auto["evening-overcast"]
    assert 1 / EXPOSURE_FACTOR <= ratio <= EXPOSURE_FACTOR


def test_night_shows_the_lamps_pool_and_the_runway_lights_without_turning_day() -> None:
    with airsim.Sensor("KMWH", camera=_camera(noise=0)) as s:
        day = s.render((0.0, 150.0, 0.0), "morning-clear").astype(np.float32)
        night = s.render((0.0, 150.0, 0.0), "night-clear").astype(np.float32)
    h = night.shape[0]
    assert night.mean() < 0.7 * day.mean()
    assert (night.max(axis=2) >= 250).sum() >= 3  # the bulbs keep their glow
    near, far = night[int(0.6 * h) :].mean(), night[int(0.3 * h) : int(0.4 * h)].mean()
    assert near > 1.3 * far  # the pool ahead is bright, the distance dimmer


def test_dusk_sweep_changes_smoothly() -> None:
    from tools.figures.camera import largest_step, sweep

    rows = sweep("KMWH", CameraConfig(resolution=TINY))["rows"]
    assert max(r["taxi_light"] for r in rows) == 1.0 and min(r["taxi_light"] for r in rows) == 0.0
    assert largest_step(rows, "mean_brightness") < 0.5  # no step takes half the change of the evening
    assert largest_step(rows, "lit_pool_fraction") < 0.5


def test_camera_settings_enter_the_dataset_digest() -> None:
    from airsim.datasets.config import Plan

    base = Plan(DatasetConfig()).digest()
    assert Plan(DatasetConfig(imaging=Imaging(noise=0))).digest() != base
    assert Plan(DatasetConfig(lights=AircraftLights(taxi="off"))).digest() != base


@pytest.mark.parametrize(
    "make, word",
    [
        (lambda: Imaging(exposure="bright"), "exposure"),
        (lambda: Imaging(noise=-1), "noise"),
        (lambda: Imaging(gain_range=(-1.0, 2.0)), "gain_range"),
        (
            lambda: Lamp(position_m=(0, 0, 1), down_deg=2, half_width_deg=10, half_height_deg=3, range_m=0),
            "range_m",
        ),
    ],
)
def test_bad_camera_settings_are_refused(make: object, word: str) -> None:
    with pytest.raises((ValidationError, ValueError), match=word):
        make()  # type: ignore[operator]


@pytest.mark.parametrize(
    "args, word",
    [(["--exposure", "bright"], "exposure"), (["--noise", "-1"], "noise"), (["--taxi-light", "dim"], "taxi")],
)
def test_bad_camera_options_are_one_line_errors(tmp_path: Path, args: list[str], word: str) -> None:
    r = cli("render", "--preview", "KMWH", "--out", str(tmp_path / "p"), "--resolution", "64x36", *args)
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.strip().splitlines() if x.strip()]
    assert len(lines) == 1 and word in lines[0], r.stderr
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize(
    "table, word",
    [
        ("[render.imaging]\ngain_range = [-1.0, 2.0]\n", "gain_range"),
        ("[render.imaging]\nexposure = 'bright'\n", "exposure"),
        (
            "[render.lights.taxi_lamp]\nposition_m = [0.0, 3.8, 1.0]\ndown_deg = 4.0\n"
            "half_width_deg = 22.0\nhalf_height_deg = 6.0\nrange_m = 0.0\n",
            "range_m",
        ),
    ],
)
def test_bad_camera_settings_in_a_study_are_one_line_errors(tmp_path: Path, table: str, word: str) -> None:
    study = tmp_path / "s.toml"
    study.write_text(f'name = "s"\n[render]\nruns = 1\n{table}'.replace("runs = 1", 'runways = ["KMWH"]'))
    r = cli("study", str(study), "--runs", str(tmp_path / "runs"))
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.strip().splitlines() if x.strip()]
    assert len(lines) == 1 and word in lines[0], r.stderr
