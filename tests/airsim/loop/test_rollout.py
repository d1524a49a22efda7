"""The batched closed loop: batches equal single runs, the P-controller keeps the runway, failures, storage."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import airsim
from airsim.loop import dynamics, rollout
from airsim.taxinet import TrueStateController, VisionController, build
from tools.figures.trajectories import top_view_png

B = 10.0  # KMWH half width
TINY_RES = (90, 50)


class Constant:
    """A state policy holding one yaw rate [rad/s]."""

    needs_images = False

    def __init__(self, u: float) -> None:
        self.u = u

    def __call__(self, states: np.ndarray, images: np.ndarray | None) -> np.ndarray:
        return np.full(len(states), self.u)


@pytest.fixture(scope="module")
def tiny_sensor() -> Iterator[airsim.Sensor]:
    with airsim.Sensor("KMWH", resolution=TINY_RES) as s:
        yield s


def _assert_same(batch: rollout.Trajectories, singles: list[rollout.Trajectories], atol: float = 0.0) -> None:
    for name in ("alive", "failure_time", "failed"):
        joined = np.concatenate([getattr(t, name) for t in singles])
        np.testing.assert_array_equal(getattr(batch, name), joined, err_msg=name)
    for name in ("states", "controls", "estimates"):
        joined = np.concatenate([getattr(t, name) for t in singles])
        np.testing.assert_allclose(getattr(batch, name), joined, rtol=0, atol=atol, err_msg=name)


def test_a_batch_of_true_state_rollouts_equals_the_same_rollouts_one_by_one() -> None:
    rng = np.random.default_rng(0)
    states = np.c_[rng.uniform(-9.5, 9.5, 12), rng.uniform(100, 250, 12), rng.uniform(-30, 30, 12)]
    states[:3] = [[9.0, 100.0, 30.0], [-9.0, 150.0, -25.0], [8.0, 200.0, 30.0]]  # too close, heading out
    ctrl = TrueStateController()
    batch = rollout.run(ctrl, "KMWH", "morning-clear", states, horizon=10.0)
    assert batch.states.shape == (12, 101, 3) and batch.times[-1] == pytest.approx(10.0)
    assert batch.failed[:3].all() and not batch.failed[3:].any()
    _assert_same(batch, [rollout.run(ctrl, "KMWH", "morning-clear", s[None], horizon=10.0) for s in states])


def test_a_batch_of_vision_rollouts_equals_the_same_rollouts_one_by_one(tiny_sensor: airsim.Sensor) -> None:
    torch.manual_seed(0)
    net = build("tiny")
    net.set_output_normalisation([0.0, 0.0], [6.0, 15.0])  # untrained, but with a steering-sized output
    ctrl = VisionController(net)
    states = np.array([[0.0, 150.0, 0.0], [5.0, 120.0, 10.0], [-8.0, 200.0, -20.0], [9.5, 180.0, 25.0]])
    kw = {"horizon": 1.0, "sensor": tiny_sensor}
    batch = rollout.run(ctrl, "KMWH", "evening-overcast", states, keep_frames=True, **kw)
    singles = [rollout.run(ctrl, "KMWH", "evening-overcast", s[None], **kw) for s in states]
    # a float32 matmul sums in another order for another batch size: equal to ~1e-8, not bitwise,
    _assert_same(batch, singles, atol=1e-4)  # and a last-bit pose difference can move a pixel by one level
    alive = batch.alive[:, :-1]
    assert (
        np.isfinite(batch.estimates[:, :-1][alive]).all() and np.isfinite(batch.controls[:, :-1][alive]).all()
    )
    assert batch.frames is not None and batch.frames.shape == (4, 11, 50, 90, 3)
    k = 3
    np.testing.assert_array_equal(
        batch.frames[1, k], tiny_sensor.render(batch.states[1, k], "evening-overcast")
    )
    np.testing.assert_allclose(batch.estimates[1, k], ctrl.estimate(batch.frames[1, k][None])[0], atol=1e-5)


def test_any_callable_policy_gets_the_images_it_asks_for(tiny_sensor: airsim.Sensor) -> None:
    seen: list[tuple[int, ...]] = []

    def policy(states: np.ndarray, images: np.ndarray | None) -> np.ndarray:
        assert images is not None
        seen.append(images.shape)
        return np.zeros(len(states))

    traj = rollout.run(
        policy, "KMWH", "night-clear", np.array([[0.0, 150.0, 0.0]] * 2), horizon=0.3, sensor=tiny_sensor
    )
    assert seen == [(2, 50, 90, 3)] * 3 and np.isnan(traj.estimates).all()


def test_state_policies_render_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_sensor(*args: object, **kwargs: object) -> None:
        raise AssertionError("a sensor was built for a state policy")

    monkeypatch.setattr(rollout, "Sensor", no_sensor)
    traj = rollout.run(TrueStateController(), "KMWH", "morning-clear", [[1.0, 150.0, 0.0]], keep_frames=True)
    assert traj.frames is None


@pytest.mark.parametrize("px0", [-6.0, -2.0, 2.0, 6.0])
def test_the_true_state_p_controller_brings_the_aircraft_back_and_stays_on_the_runway(px0: float) -> None:
    traj = rollout.run(TrueStateController(), "KMWH", "morning-clear", [[px0, 100.0, 0.0]], horizon=20.0)
    px = traj.states[0, :, 0]
    assert not traj.failed[0] and np.abs(px).max() <= abs(px0) + 1e-9
    assert abs(px[-1]) < 0.1 * abs(px0)  # converged toward the centreline
    assert (np.sign(traj.controls[0, :5]) == -np.sign(px0)).all()  # first steers toward it


def test_a_straight_run_fails_at_the_first_sample_past_the_edge() -> None:
    px0, th0 = 4.0, 20.0
    traj = rollout.run(Constant(0.0), "KMWH", "morning-clear", [[px0, 120.0, th0], [0.0, 120.0, 0.0]])
    crossing = (B - px0) / (dynamics.SPEED_MPS * math.sin(math.radians(th0)))  # px0 + v t sin(th0) = B
    k = math.ceil(crossing / dynamics.CONTROL_PERIOD_S)
    assert traj.failed.tolist() == [True, False]
    assert (
        traj.failure_time[0] == pytest.approx(k * dynamics.CONTROL_PERIOD_S)
        and traj.failure_time[1] == np.inf
    )
    assert traj.states[0, k, 0] >= B > traj.states[0, k - 1, 0]
    assert np.isnan(traj.states[0, k + 1 :]).all() and np.isnan(traj.controls[0, k:]).all()
    assert traj.alive[0, :k].all() and not traj.alive[0, k:].any() and traj.alive[1].all()
    np.testing.assert_array_equal(traj.final_states[0], traj.states[0, k])


def test_an_aircraft_starting_off_the_runway_has_failed_at_time_zero() -> None:
    traj = rollout.run(TrueStateController(), "KMWH", "morning-clear", [[-12.0, 150.0, 0.0]])
    assert traj.failure_time[0] == 0.0 and np.isnan(traj.states[0, 1:]).all()


def test_per_aircraft_speeds_are_used() -> None:
    traj = rollout.run(
        Constant(0.0), "KMWH", "morning-clear", [[0.0, 100.0, 0.0]] * 2, horizon=2.0, speed_mps=[5.0, 0.0]
    )
    assert traj.states[0, -1, 1] == pytest.approx(110.0) and traj.states[1, -1, 1] == 100.0


def test_trajectories_round_trip_through_disk_and_draw_from_above(tmp_path: Path) -> None:
    states = [[3.0, 120.0, 0.0], [9.0, 110.0, 30.0], [-5.0, 130.0, -5.0]]
    traj = rollout.run(TrueStateController(), "KMWH", "morning-clear", states, horizon=6.0)
    back = rollout.Trajectories.load(traj.save(tmp_path / "traj"))
    for name in ("times", "states", "controls", "estimates", "alive", "failure_time", "failed", "speed_mps"):
        np.testing.assert_array_equal(getattr(back, name), getattr(traj, name), err_msg=name)
    assert (back.runway, back.condition, back.dt, back.frames) == ("KMWH", "morning-clear", 0.1, None)
    png = top_view_png(traj, tmp_path / "top.png")
    img = cv2.imread(str(png))
    assert img is not None and img.shape == (480, 1200, 3)
    red = (img[..., 2] > 150) & (img[..., 1] < 90) & (img[..., 0] < 90)  # the failed run and its marker
    assert traj.failed.sum() == 1 and red.sum() > 50


def test_bad_policies_and_mismatched_sensors_are_one_line_errors(tiny_sensor: airsim.Sensor) -> None:
    with pytest.raises(ValueError, match="`policy` must return 2 finite yaw rates"):
        rollout.run(lambda s, i: np.zeros(3), "KMWH", "morning-clear", np.zeros((2, 3)), sensor=tiny_sensor)
    with pytest.raises(ValueError, match="`sensor` must render runway KATL; got a sensor of KMWH"):
        rollout.run(Constant(0.0), "KATL", "morning-clear", np.zeros((1, 3)), sensor=tiny_sensor)
    with pytest.raises(ValueError, match="`horizon` must be a finite number of seconds > 0; got -1"):
        rollout.run(Constant(0.0), "KMWH", "morning-clear", np.zeros((1, 3)), horizon=-1)
