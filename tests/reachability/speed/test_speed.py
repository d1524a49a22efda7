"""Speed as a fourth state: the speed pipeline's exact reference against rollouts and a closed form, its NRT."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

import airsim
from airsim.loop import dynamics, rollout
from airsim.loop.rollout import Action
from reachability import (
    PolicySamples,
    SpeedFlowBRT,
    SpeedPolicy,
    SpeedTube,
    TrainConfig,
    flow_brt,
    sample_state_policy,
    train_speed,
)
from reachability.speed.nrt import speed_residual
from reachability.value_net import Normalisation
from safety.mitigation import SafetyPipeline, SpeedFallback

RUNWAY, DAY, NIGHT = "KMWH", "morning-clear", "night-clear"
B = airsim.runway(RUNWAY).half_width_m  # KMWH: 10 m


class Steer:
    """A state policy ``u = tan(-k_px px - k_th theta)``: weak gains leave some starts failing."""

    needs_images = False

    def __init__(self, k_px: float = 0.01, k_th: float = 0.004) -> None:
        self.k_px, self.k_th = k_px, k_th

    def __call__(self, states: np.ndarray, images: object) -> np.ndarray:
        x = np.asarray(states, np.float64)
        return np.tan(-self.k_px * x[:, 0] - self.k_th * x[:, 2])


def _samples(policy: Steer | None = None, grid: tuple[int, int, int] = (21, 5, 21)) -> PolicySamples:
    return sample_state_policy(policy or Steer(), RUNWAY, [DAY, NIGHT], grid=grid)


def _speed_policy(samples: PolicySamples, flag: np.ndarray, decel: float) -> SpeedPolicy:
    return SpeedPolicy.from_samples(samples, flag, decel)


class FieldPipeline:
    """The sampled speed pipeline as a rollout policy: the field's ``u``, the speed lowered by ``a phi dt`` per frame."""

    needs_images = False

    def __init__(self, policy: SpeedPolicy, row: int) -> None:
        self.policy, self.row = policy, row
        self.speed_mps = policy.v0

    def decide(self, states: np.ndarray, images: object, speed_mps: np.ndarray) -> Action:
        x = torch.from_numpy(np.asarray(states, np.float64))
        c = torch.full((len(x),), self.row)
        phi = self.policy.flags(x, c).numpy()
        v = np.maximum(speed_mps - self.policy.decel_mps2 * dynamics.CONTROL_PERIOD_S * phi, 0.0)
        return Action(u=self.policy.u(x, c).numpy(), speed_mps=v, flags=phi > 0.5)


@pytest.fixture(scope="module")
def tiny_sensor() -> Iterator[airsim.Sensor]:
    with airsim.Sensor(RUNWAY, resolution=(90, 50)) as s:
        yield s


def _braking_distance(v0: float, a: float, dt: float, steps: int) -> float:
    """Distance of the sampled loop braking on every frame: the speed is lowered, then held over the frame."""
    return sum(max(v0 - a * dt * k, 0.0) * dt for k in range(1, steps + 1))


def test_the_reference_of_a_braking_straight_run_is_its_closed_form_and_matches_the_rendered_pipeline(
    tiny_sensor: airsim.Sensor,
) -> None:
    s = sample_state_policy(Steer(0.0, 0.0), RUNWAY, [DAY, NIGHT], grid=(5, 3, 5))
    flag = s.condition_index == 0  # every day frame flagged, no night frame
    a = 1.0
    ref = SpeedFlowBRT(_speed_policy(s, flag, a))
    rng = np.random.default_rng(0)
    x = np.c_[rng.uniform(-8, 8, 40), rng.uniform(100, 250, 40), rng.uniform(-30, 30, 40)]
    D = _braking_distance(5.0, a, 0.1, 100)  # a stop after 5 s
    assert pytest.approx(12.25, abs=1e-9) == D
    side = x[:, 0] + np.sin(np.deg2rad(x[:, 2])) * D
    np.testing.assert_allclose(ref.value(x, DAY), B - np.maximum(np.abs(x[:, 0]), np.abs(side)), atol=1e-9)
    np.testing.assert_allclose(
        ref.value(x, NIGHT), flow_brt(s).value(x, NIGHT), atol=1e-12
    )  # no flags: the VBC's
    np.testing.assert_allclose(ref.value4(x, 0.0, DAY), B - np.abs(x[:, 0]))  # standing still

    # the real pipeline (renders, a detector, the speed fallback) from the same starts: the same failures
    class DayFlags:
        def flag(self, images: np.ndarray) -> np.ndarray:
            return images.reshape(len(images), -1).mean(axis=1) > 90  # day renders ~115, night ~60

    class Straight:
        needs_images = True

        def act(self, states: np.ndarray, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return np.zeros(len(states)), np.zeros((len(states), 2))

    pipe = SafetyPipeline(Straight(), DayFlags(), SpeedFallback(decel_mps2=a))
    for cond in (DAY, NIGHT):
        traj = rollout.run(pipe, RUNWAY, cond, x, horizon=10.0, sensor=tiny_sensor)
        assert traj.flags is not None
        seen = traj.flags[:, :-1][traj.alive[:, :-1]]  # the frames each aircraft saw
        assert seen.all() if cond == DAY else not seen.any()
        np.testing.assert_array_equal(traj.failed, ref.value(x, cond) <= 0, err_msg=cond)
    assert (ref.value(x, DAY) <= 0).sum() < (ref.value(x, NIGHT) <= 0).sum()  # braking saves starts


def test_the_reference_is_the_rollout_loop_of_the_fields_with_partial_flags() -> None:
    s = _samples()
    flag = (np.abs(s.states[:, 2]) > 10) & (s.condition_index == 1)  # at night, steep headings flagged
    sp = _speed_policy(s, flag, 0.5)
    ref = SpeedFlowBRT(sp)
    rng = np.random.default_rng(1)
    x = np.c_[rng.uniform(-8.9, 8.9, 300), rng.uniform(100, 250, 300), rng.uniform(-30, 30, 300)]
    traj = rollout.run(FieldPipeline(sp, 1), RUNWAY, NIGHT, x, horizon=10.0)
    np.testing.assert_array_equal(traj.failed, ref.value(x, NIGHT) <= 0)
    assert 0 < traj.failed.sum() < len(x)
    assert traj.speeds is not None and np.nanmin(traj.speeds) < 4.0  # slowed on the flagged frames
    with pytest.raises(ValueError, match=r"`speed_mps` must be finite speeds in \[0, 5\] m/s; got 6"):
        ref.value4(x[:2], 6.0, NIGHT)


def test_the_speed_residual_vanishes_on_the_analytic_value_and_a_sign_flip_fails_it() -> None:
    s = sample_state_policy(Steer(0.0, 0.0), RUNWAY, [DAY], grid=(5, 3, 5))
    a = 0.4
    sp = _speed_policy(s, np.ones(len(s), bool), a)
    norm = Normalisation.of(sp.domain, sp.table)

    class Analytic(torch.nn.Module):
        """V = B - (px + sin(theta) D(v, t)) for px, theta > 0 under u = 0, v' = -a (sign = -1 flips v')."""

        def __init__(self, sign: float = 1.0) -> None:
            super().__init__()
            self.norm, self.sign = norm, sign

        def forward(self, x: torch.Tensor, t: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
            v, th = x[:, 3], x[:, 2] * (math.pi / 180)
            D = v * t - self.sign * a * t**2 / 2  # no stop within t: v > a t below
            return B - (x[:, 0] + torch.sin(th) * D)

    n = 256
    g = torch.Generator().manual_seed(0)
    x = torch.stack(
        [
            1 + 4 * torch.rand(n, generator=g),
            100 + 150 * torch.rand(n, generator=g),
            5 + 20 * torch.rand(n, generator=g),
            4 + torch.rand(n, generator=g),
        ],
        dim=1,
    ).double()
    t = 9 * torch.rand(n, generator=g).double()  # a t < 3.6 < v: still moving
    c = torch.zeros(n, dtype=torch.long)
    params = torch.from_numpy(sp.table.params)
    r, _ = speed_residual(Analytic(), sp, params, x, t, c)  # type: ignore[arg-type]
    assert r.abs().max() < 1e-9
    r_flip, _ = speed_residual(Analytic(-1.0), sp, params, x, t, c)  # type: ignore[arg-type]
    assert r_flip.abs().mean() > 0.05


def test_the_speed_nrt_agrees_with_its_exact_reference_and_is_loaded_when_done(tmp_path: Path) -> None:
    s = _samples()
    flag = (np.abs(s.states[:, 2]) > 10) & (s.condition_index == 1)
    sp = _speed_policy(s, flag, 1.0)
    ref, vbc = SpeedFlowBRT(sp), flow_brt(s)
    assert ref.volume_safe_start(NIGHT) < vbc.volume_safe_start(NIGHT)  # braking at night shrinks the tube
    assert ref.volume_safe_start(DAY) == vbc.volume_safe_start(DAY)
    cfg = TrainConfig(
        hidden=64, iterations=300, points=2048, supervise_points=2048, supervise_pool=16384, lr=1e-3
    )
    tube = train_speed(sp, cfg, out=tmp_path / "speed", progress=False)
    for cond in (DAY, NIGHT):
        cmp = tube.compare(ref, cond)
        assert cmp["iou"] > 0.85 and cmp["false_safe"] < 0.01, (cond, cmp)
    again = train_speed(sp, cfg, out=tmp_path / "speed", progress=False)  # finished: loaded, not retrained
    assert again.card["training"]["train_time_s"] == tube.card["training"]["train_time_s"]
    x = tube.cell_centres((6, 2, 6), safe_start=True)
    np.testing.assert_allclose(SpeedTube.load(tmp_path / "speed").value(x, NIGHT), tube.value(x, NIGHT))
    at_rest = tube.value4(x, 0.0, DAY) - (B - np.abs(x[:, 0]))  # standing still, V = l(x)
    assert at_rest.max() <= 0 and at_rest.mean() > -0.2, at_rest


def test_a_speed_policy_refuses_flags_and_fields_that_do_not_fit() -> None:
    s = _samples(grid=(5, 3, 5))
    with pytest.raises(ValueError, match=r"`flags` must be \(150,\) bool, one per sample"):
        SpeedPolicy.from_samples(s, np.ones(3, bool), 0.25)
    with pytest.raises(ValueError, match="`decel_mps2` must be a finite deceleration >= 0"):
        SpeedPolicy.from_samples(s, np.ones(len(s), bool), -1.0)
    with pytest.raises(ValueError, match="`config` must use form 'exact' and focus_fraction 0"):
        train_speed(SpeedPolicy.from_samples(s, np.ones(len(s), bool), 0.25), TrainConfig(focus_fraction=0.5))
