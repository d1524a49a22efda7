"""The safety pipeline: the switch, the two fallbacks, rollouts with flags and speeds, and pipeline samples."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import airsim
from airsim.datasets import Dataset
from airsim.loop import dynamics, rollout
from airsim.loop.jobs import concat
from airsim.taxinet import VisionController, save, tiny_features, train
from reachability import PolicySamples, SpeedFlowBRT, flow_brt, grid_brt
from reachability.vision_samples import sample_policy
from safety.detector import DetectorTrainConfig, FailureDetector, calibrate, detector_inputs, train_detector
from safety.mitigation import (
    GPSFallback,
    SafetyPipeline,
    SpeedFallback,
    flag_dataset,
    pipeline_samples,
    speed_policy,
)
from tools.figures.trajectories import top_view_png

TINY_RES = (90, 50)
DAY, NIGHT = "morning-clear", "night-overcast"


@pytest.fixture(scope="module")
def tiny_sensor() -> Iterator[airsim.Sensor]:
    with airsim.Sensor("KMWH", resolution=TINY_RES) as s:
        yield s


class ConstantVBC:
    """Controller stub: the same yaw rate and estimate for every image."""

    needs_images = True

    def __init__(self, u: float = 0.05, estimate: tuple[float, float] = (1.0, 2.0)) -> None:
        self.u, self.estimate = u, estimate

    def act(self, states: np.ndarray, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        assert images is not None and len(images) == len(states)
        return np.full(len(images), self.u), np.tile(self.estimate, (len(images), 1))


class Bright:
    """Detector stub: flags images brighter than ``level`` (mean over pixels)."""

    def __init__(self, level: float = 128.0) -> None:
        self.level = level

    def flag(self, images: np.ndarray) -> np.ndarray:
        return images.reshape(len(images), -1).mean(axis=1) > self.level


class Schedule:
    """Detector stub: on its k-th call flags the aircraft ``mask[k]`` names (all while ``mask`` is a bool)."""

    def __init__(self, mask: np.ndarray | bool) -> None:
        self.mask, self.calls = mask, 0

    def flag(self, images: np.ndarray) -> np.ndarray:
        m = self.mask if isinstance(self.mask, bool) else self.mask[self.calls]
        self.calls += 1
        return np.broadcast_to(np.asarray(m, bool), (len(images),)).copy()


def _p_control(px: np.ndarray, th: np.ndarray) -> np.ndarray:
    """The control law written out: u = tan(clip(-0.74 px - 0.44 theta, +-25 deg))."""
    return np.tan(np.deg2rad(np.clip(-0.74 * px - 0.44 * th, -25.0, 25.0)))


# -- the switch ---------------------------------------------------------------------------------
def test_the_switch_uses_the_gps_fallback_exactly_on_flagged_frames() -> None:
    images = np.zeros((6, 8, 8, 3), np.uint8)
    images[[1, 4]] = 200  # the bright ones are flagged
    states = np.c_[np.linspace(-5, 5, 6), np.full(6, 150.0), np.linspace(10, -10, 6)]
    pipe = SafetyPipeline(ConstantVBC(0.05, (1.0, 2.0)), Bright(), GPSFallback(seed=3))
    a = pipe.decide(states, images, np.full(6, 5.0))
    noise = np.random.default_rng(3).standard_normal((6, 2))  # one (2,) draw per aircraft, every aircraft
    gps = states[:, [0, 2]] + noise
    want = np.full(6, 0.05)
    want[[1, 4]] = _p_control(gps[[1, 4], 0], gps[[1, 4], 1])
    np.testing.assert_allclose(a.u, want, rtol=0, atol=1e-12)
    assert a.flags is not None and a.flags.tolist() == [False, True, False, False, True, False]
    assert a.estimates is not None and a.speed_mps is not None
    np.testing.assert_allclose(a.estimates[[1, 4]], gps[[1, 4]])
    np.testing.assert_array_equal(a.estimates[[0, 2, 3, 5]], np.tile([1.0, 2.0], (4, 1)))
    np.testing.assert_array_equal(a.speed_mps, 5.0)
    np.testing.assert_array_equal(pipe.last_flags, a.flags)
    u, est = pipe.act(states, images)  # the plain policy interface gives the same switch
    assert u.shape == (6,) and est.shape == (6, 2) and (u[[0, 2, 3, 5]] == 0.05).all()


def test_a_pipeline_rollout_records_flags_and_steers_by_the_fallback_only_when_flagged(
    tiny_sensor: airsim.Sensor,
) -> None:
    steps = 12
    rng = np.random.default_rng(0)
    mask = rng.random((steps, 3)) < 0.4  # which aircraft the detector flags at each step
    starts = np.array([[2.0, 120.0, 0.0], [-3.0, 150.0, 5.0], [0.0, 180.0, -5.0]])
    pipe = SafetyPipeline(ConstantVBC(0.02), Schedule(mask), GPSFallback(seed=5))
    traj = rollout.run(pipe, "KMWH", DAY, starts, horizon=steps * 0.1, sensor=tiny_sensor)
    assert traj.flags is not None and traj.speeds is not None and not traj.failed.any()
    np.testing.assert_array_equal(traj.flags[:, :steps], mask.T)
    assert not traj.flags[:, steps].any() and np.isnan(traj.speeds[:, steps]).all()
    np.testing.assert_array_equal(traj.speeds[:, :steps], 5.0)  # GPS never touches the speed
    twin = GPSFallback(seed=5)  # replay the noise: one draw per live aircraft per step
    for k in range(steps):
        u_gps, _ = twin.act(traj.states[:, k])
        want = np.where(mask[k], u_gps, 0.02)
        np.testing.assert_allclose(traj.controls[:, k], want, rtol=0, atol=1e-12)


def test_a_pipeline_that_never_flags_is_the_vbc(tiny_sensor: airsim.Sensor) -> None:
    torch.manual_seed(0)
    net = airsim.taxinet.build("tiny")
    net.set_output_normalisation([0.0, 0.0], [6.0, 15.0])
    vbc = VisionController(net)
    starts = np.array([[1.0, 120.0, 5.0], [-4.0, 160.0, -10.0]])
    kw = {"horizon": 1.0, "sensor": tiny_sensor}
    plain = rollout.run(vbc, "KMWH", DAY, starts, **kw)
    for fb in (GPSFallback(), SpeedFallback(5.0)):
        piped = rollout.run(SafetyPipeline(vbc, Schedule(False), fb), "KMWH", DAY, starts, **kw)
        for name in ("states", "controls", "estimates", "alive"):
            np.testing.assert_array_equal(getattr(piped, name), getattr(plain, name), err_msg=name)


# -- the speed fallback -------------------------------------------------------------------------
def test_persistent_flags_stop_the_aircraft_while_the_vbc_keeps_steering(tiny_sensor: airsim.Sensor) -> None:
    pipe = SafetyPipeline(
        ConstantVBC(0.0), Schedule(True), SpeedFallback(decel_mps2=5.0)
    )  # 0.5 m/s per 0.1 s frame
    assert pipe.speed_mps == 5.0
    traj = rollout.run(pipe, "KMWH", DAY, [[0.0, 120.0, 0.0]], horizon=2.0, sensor=tiny_sensor)
    assert traj.speeds is not None and traj.flags is not None
    v = traj.speeds[0, :-1]  # (20,) speed over each step
    np.testing.assert_allclose(v, np.maximum(5.0 - 0.5 * np.arange(1, 21), 0.0))  # 4.5, 4.0, ..., 0, 0
    assert traj.flags[0, :-1].all() and traj.speed_mps[0] == 5.0
    np.testing.assert_array_equal(traj.controls[0, :-1], 0.0)  # the VBC's steering throughout
    py = traj.states[0, :, 1]
    np.testing.assert_allclose(np.diff(py), v * 0.1, atol=1e-9)  # straight ahead at the held speed
    assert py[-1] == pytest.approx(120.0 + 0.1 * 0.5 * (9 + 8 + 7 + 6 + 5 + 4 + 3 + 2 + 1))
    assert not traj.failed[0] and (traj.states[0, 10:] == traj.states[0, 10]).all()  # stopped at k = 10


def test_the_speed_holds_on_safe_frames_and_the_start_speed_is_the_fallbacks(
    tiny_sensor: airsim.Sensor,
) -> None:
    mask = np.zeros((15, 1), bool)
    mask[:4] = True  # four flagged frames, then safe ones
    pipe = SafetyPipeline(ConstantVBC(0.03), Schedule(mask), SpeedFallback(decel_mps2=5.0, v0=4.0))
    traj = rollout.run(pipe, "KMWH", DAY, [[1.0, 120.0, 0.0]], horizon=1.5, sensor=tiny_sensor)
    assert traj.speeds is not None and traj.speed_mps[0] == 4.0
    np.testing.assert_allclose(traj.speeds[0, :-1], [3.5, 3.0, 2.5, 2.0] + [2.0] * 11)
    np.testing.assert_array_equal(traj.controls[0, :-1], 0.03)
    x = np.array([1.0, 120.0, 0.0])
    for k in range(15):  # the closed form integrated at each step's recorded speed
        x = dynamics.step(x, 0.03, 0.1, traj.speeds[0, k])
        np.testing.assert_allclose(traj.states[0, k + 1], x, atol=1e-9)
    override = rollout.run(
        SafetyPipeline(ConstantVBC(), Schedule(False), SpeedFallback(v0=4.0)),
        "KMWH",
        DAY,
        [[1.0, 120.0, 0.0]],
        horizon=0.3,
        sensor=tiny_sensor,
        speed_mps=2.0,
    )
    assert override.speeds is not None and (override.speeds[0, :-1] == 2.0).all()


def test_the_aircraft_stopped_by_flags_stays_stopped_unless_recovery_is_on(
    tiny_sensor: airsim.Sensor,
) -> None:
    mask = np.zeros((30, 1), bool)
    mask[:12] = True  # a stop (10 flagged frames at 0.5 m/s), then safe frames
    kept = SafetyPipeline(ConstantVBC(0.0), Schedule(mask), SpeedFallback(decel_mps2=5.0))
    still = rollout.run(kept, "KMWH", DAY, [[0.0, 120.0, 0.0]], horizon=3.0, sensor=tiny_sensor)
    assert still.speeds is not None and (still.speeds[0, 9:-1] == 0.0).all()  # the paper: no speeding up
    pipe = SafetyPipeline(ConstantVBC(0.0), Schedule(mask), SpeedFallback(decel_mps2=5.0, recover=True))
    traj = rollout.run(pipe, "KMWH", DAY, [[0.0, 120.0, 0.0]], horizon=3.0, sensor=tiny_sensor)
    assert traj.speeds is not None
    v = traj.speeds[0, :-1]
    assert (v[9:12] == 0.0).all()  # stopped
    np.testing.assert_allclose(v[12:22], 0.5 * np.arange(1, 11))  # back up to 5 m/s at the same rate
    assert (v[22:] == 5.0).all() and traj.states[0, -1, 1] > traj.states[0, 12, 1]


def test_speed_fallback_slows_only_flagged_rows_and_rejects_bad_settings() -> None:
    fb = SpeedFallback(decel_mps2=0.1)  # 0.01 m/s per 0.1 s frame
    assert fb.decrement_mps == pytest.approx(0.01)
    assert SpeedFallback().decrement_mps == pytest.approx(0.025)  # 0.25 m/s^2: the paper's 0.01 m/s at 25 Hz
    assert SpeedFallback(frame_s=0.04).decrement_mps == pytest.approx(0.01)
    v = fb.slow(np.array([5.0, 5.0, 0.005, 0.0]), np.array([True, False, True, True]))
    np.testing.assert_allclose(v, [4.99, 5.0, 0.0, 0.0])
    np.testing.assert_allclose(fb.slow(np.array([4.0, 5.0]), np.zeros(2, bool)), [4.0, 5.0])  # no recovery
    v = SpeedFallback(0.1, recover=True).slow(np.array([4.0, 4.995, 5.0]), np.zeros(3, bool))
    np.testing.assert_allclose(v, [4.01, 5.0, 5.0])
    with pytest.raises(ValueError, match="`decel_mps2` must be a finite deceleration >= 0"):
        SpeedFallback(decel_mps2=-0.1)
    with pytest.raises(ValueError, match="`frame_s` must be a finite frame period > 0"):
        SpeedFallback(frame_s=0.0)
    with pytest.raises(ValueError, match="`v0` must be a finite speed >= 0"):
        SpeedFallback(v0=float("nan"))
    with pytest.raises(ValueError, match=r"`flags` must be \(2,\) bool"):
        fb.slow(np.ones(2), np.ones(3, bool))
    with pytest.raises(ValueError, match="`detector` must have a `flag` method"):
        SafetyPipeline(ConstantVBC(), object(), fb)  # type: ignore[arg-type]


# -- the GPS fallback ---------------------------------------------------------------------------
def test_gps_noise_is_standard_normal_per_component_and_seeded() -> None:
    n = 200_000
    states = np.c_[np.full(n, 2.0), np.full(n, 150.0), np.full(n, -4.0)]
    noise = GPSFallback(seed=0).estimate(states) - states[:, [0, 2]]  # (n, 2)
    assert np.abs(noise.mean(axis=0)).max() < 0.01  # ~4 standard errors (1 / sqrt(n) = 0.0022)
    np.testing.assert_allclose(noise.std(axis=0), 1.0, atol=0.01)
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.01
    # normal, not merely unit variance: the share within one sigma is 0.6827
    np.testing.assert_allclose((np.abs(noise) < 1).mean(axis=0), 0.6827, atol=0.005)
    scaled = GPSFallback(std=(2.0, 0.5), seed=0).estimate(states) - states[:, [0, 2]]
    np.testing.assert_allclose(scaled, noise * [2.0, 0.5], atol=1e-12)
    u, est = GPSFallback(seed=7).act(states[:100])
    np.testing.assert_array_equal(GPSFallback(seed=7).act(states[:100])[0], u)  # same seed, same controls
    assert not np.array_equal(GPSFallback(seed=8).act(states[:100])[0], u)
    np.testing.assert_allclose(u, _p_control(est[:, 0], est[:, 1]), rtol=0, atol=1e-12)


# -- a real rendered case -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def vbc(sensors: dict) -> VisionController:
    """TinyTaxiNet trained on 400 small real morning renders (~4 s): it keeps the runway by day, not at night."""
    rng = np.random.default_rng(0)
    n = 400
    states = np.c_[rng.uniform(-10, 10, n), rng.uniform(100, 250, n), rng.uniform(-20, 20, n)]
    images = sensors["KMWH"].render_batch(states, DAY)
    model, _ = train(
        tiny_features(images), states[:, [0, 2]], arch="tiny", seed=1, epochs=150, progress=False
    )
    return VisionController(model)


@pytest.fixture(scope="module")
def detector(sensors: dict) -> FailureDetector:
    """A real DetectorNet trained on day (0) vs night (1) renders, conformally calibrated on held-out night ones.

    Night is where the day-trained VBC fails from most starts (checked below), so "night"
    is the failure label of this small case.
    """
    rng = np.random.default_rng(1)
    n = 160
    states = np.c_[rng.uniform(-10, 10, n), rng.uniform(100, 250, n), rng.uniform(-25, 25, n)]
    s = sensors["KMWH"]
    day, night = s.render_batch(states, DAY), s.render_batch(states, NIGHT)
    x = detector_inputs(np.concatenate([day[:120], night[:120]]))
    y = np.r_[np.zeros(120, np.int64), np.ones(120, np.int64)]
    det, _ = train_detector(x, y, DetectorTrainConfig(epochs=8, seed=0, val_fraction=0.0), progress=False)
    return det.calibrated(calibrate(det.score(night[120:]), alpha=0.1))  # 40 failures: k = 37


def test_on_real_renders_the_pipeline_fails_no_more_often_than_the_vbc(
    sensors: dict, vbc: VisionController, detector: FailureDetector
) -> None:
    rng = np.random.default_rng(3)
    m = 10
    side = rng.choice([-1.0, 1.0], m)
    starts = np.c_[side * rng.uniform(5, 9, m), rng.uniform(100, 200, m), side * rng.uniform(5, 25, m)]
    kw = {"horizon": 10.0, "sensor": sensors["KMWH"]}
    failures = {}
    for cond in (DAY, NIGHT):
        plain = rollout.run(vbc, "KMWH", cond, starts, **kw)
        piped = rollout.run(SafetyPipeline(vbc, detector, GPSFallback()), "KMWH", cond, starts, **kw)
        assert piped.flags is not None
        flagged = piped.flags[piped.alive].mean()  # share of the frames seen that were flagged
        failures[cond] = (int(plain.failed.sum()), int(piped.failed.sum()), float(flagged))
    (day_vbc, day_pipe, day_flag), (night_vbc, night_pipe, night_flag) = failures[DAY], failures[NIGHT]
    assert day_pipe <= day_vbc and night_pipe <= night_vbc, failures
    # the VBC fails from most starts at night (the taxi light shows it some); the pipeline saves some
    assert night_vbc >= m // 2 and night_pipe < night_vbc, failures
    assert night_flag > 0.9 and day_flag < 0.1, failures


# -- pipeline samples ---------------------------------------------------------------------------
def test_pipeline_samples_replace_u_exactly_on_flagged_rows_and_feed_the_grid_solver(
    vbc: VisionController, detector: FailureDetector, tmp_path: Path
) -> None:
    save(vbc.model, tmp_path / "vbc")
    out = tmp_path / "sampled"
    grid = (5, 2, 5)
    vs = sample_policy(
        tmp_path / "vbc",
        "KMWH",
        [DAY, NIGHT],
        out,
        grid=grid,
        resolution=(180, 100),
        images="all",  # the detector reads the renders below
        workers=0,
        progress=False,
    )
    ds = Dataset(out / "images")
    flags = flag_dataset(ds, detector)
    assert flags.shape == (100,) and flags[50:].all() and not flags[:50].any()  # night rows only
    ps = pipeline_samples(PolicySamples.load(out / "samples"), ds, detector, GPSFallback(seed=4))
    noise = np.random.default_rng(4).standard_normal((100, 2))  # one draw per sample, row order
    gps = vs.states[:, [0, 2]].astype(np.float64) + noise
    np.testing.assert_array_equal(ps.u[~flags], vs.u[~flags])
    np.testing.assert_allclose(ps.u[flags], _p_control(gps[flags, 0], gps[flags, 1]), atol=1e-6)
    np.testing.assert_allclose(ps.estimates[flags], gps[flags], atol=1e-5)
    np.testing.assert_array_equal(ps.states, vs.states)
    assert ps.grid_shape == grid and ps.config["n_flagged"] == 50 and ps.config["fallback"]["seed"] == 4
    back = PolicySamples.load(ps.save(tmp_path / "pipe"))
    np.testing.assert_array_equal(back.u, ps.u)
    ref, ref_vbc = grid_brt(ps, shape=(21, 3, 21)), grid_brt(vs, shape=(21, 3, 21))  # solvers take them as is
    unsafe, unsafe_vbc = (
        (ref.values <= 0).double().mean((1, 2, 3)),
        (ref_vbc.values <= 0).double().mean((1, 2, 3)),
    )
    assert unsafe[0] == unsafe_vbc[0] and unsafe[1] < unsafe_vbc[1], (unsafe, unsafe_vbc)  # smaller at night
    # the speed pipeline of the same renders: speed a 4th state, the detector's flags as a field
    sp = speed_policy(PolicySamples.load(out / "samples"), ds, detector, SpeedFallback(decel_mps2=1.0))
    np.testing.assert_array_equal(sp.flags.values.reshape(-1).numpy(), flags.astype(float))
    np.testing.assert_allclose(sp.u.values.reshape(-1).numpy(), vs.u, atol=1e-6)
    slowed, plain = SpeedFlowBRT(sp), flow_brt(vs)
    assert slowed.volume_safe_start(DAY) == plain.volume_safe_start(DAY)  # nothing flagged by day
    assert slowed.volume_safe_start(NIGHT) < plain.volume_safe_start(NIGHT)  # braking at night saves starts
    with pytest.raises(ValueError, match="`fallback` must be a SpeedFallback without recovery"):
        speed_policy(vs, ds, detector, SpeedFallback(recover=True))
    with pytest.raises(ValueError, match="`fallback` must be a GPSFallback"):
        pipeline_samples(vs, ds, detector, SpeedFallback())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="`images` must hold one render per sample"):
        pipeline_samples(_head(vs, 50), ds, detector)


def _head(s: PolicySamples, n: int) -> PolicySamples:
    return PolicySamples(
        states=s.states[:n],
        condition=s.condition[:n],
        condition_names=s.condition_names[:1],
        condition_index=s.condition_index[:n],
        estimates=s.estimates[:n],
        u=s.u[:n],
        domain=s.domain,
    )


# -- storage and figures ------------------------------------------------------------------------
def test_pipeline_trajectories_round_trip_and_old_files_still_load(
    tiny_sensor: airsim.Sensor, tmp_path: Path
) -> None:
    mask = np.zeros((10, 2), bool)
    mask[2:6, 0] = True
    pipe = SafetyPipeline(ConstantVBC(0.01), Schedule(mask), SpeedFallback(5.0))
    traj = rollout.run(
        pipe, "KMWH", DAY, [[0.0, 120.0, 0.0], [2.0, 140.0, 0.0]], horizon=1.0, sensor=tiny_sensor
    )
    back = rollout.Trajectories.load(traj.save(tmp_path / "new"))
    assert back.speeds is not None and back.flags is not None
    np.testing.assert_array_equal(back.speeds, traj.speeds)
    np.testing.assert_array_equal(back.flags, traj.flags)
    both = concat([traj, back])  # chunks of a run are stacked with their flags and speeds
    assert both.speeds is not None and both.flags is not None and both.flags.shape == (4, 11)
    # a file of the format before speeds and flags existed: the eight arrays and the manifest
    old = tmp_path / "old"
    old.mkdir()
    arrays = {k: getattr(traj, k) for k in rollout._ARRAYS}
    np.savez_compressed(old / "arrays.npz", **arrays)
    manifest = {"schema": "trajectories/1", "runway": "KMWH", "condition": DAY, "dt": 0.1, "meta": {}}
    (old / "manifest.json").write_text(json.dumps(manifest))
    legacy = rollout.Trajectories.load(old)
    assert legacy.speeds is None and legacy.flags is None and legacy.frames is None
    np.testing.assert_array_equal(legacy.states, traj.states)
    with pytest.raises(ValueError, match="`color_by='speed'` needs per-step `speeds`"):
        top_view_png(legacy, tmp_path / "no.png", color_by="speed")


def test_the_top_view_colours_a_pipeline_path_by_speed(tiny_sensor: airsim.Sensor, tmp_path: Path) -> None:
    pipe = SafetyPipeline(ConstantVBC(0.0), Schedule(True), SpeedFallback(2.5))
    traj = rollout.run(
        pipe, "KMWH", DAY, [[3.0, 110.0, 0.0], [-3.0, 110.0, 0.0]], horizon=3.0, sensor=tiny_sensor
    )
    png = top_view_png(traj, tmp_path / "speed.png", color_by="speed")
    img = cv2.imread(str(png))
    assert img is not None and img.shape[:2] == (480, 1200)
    b, g, r = (img[..., i].astype(int) for i in range(3))
    yellow = (r > 200) & (g > 200) & (b < 90)  # viridis at the top speed
    purple = (r > 50) & (r < 110) & (g < 40) & (b > 70)  # viridis near a stop
    assert yellow.sum() > 50 and purple.sum() > 50
    with pytest.raises(ValueError, match="`color_by` must be 'outcome' or 'speed'"):
        top_view_png(traj, tmp_path / "x.png", color_by="flags")
