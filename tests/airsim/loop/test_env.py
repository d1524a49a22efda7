"""The taxiing task as a dm_env environment: it follows rollout.run, ends episodes as documented, is seeded."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import dm_env
import numpy as np
import pytest
import torch
from absl.testing import absltest
from dm_env import test_utils

import airsim
from airsim.infra.errors import InputError
from airsim.loop import rollout
from airsim.loop.env import MAX_YAW_RATE, EnvironmentClosed, TaxiEnv
from airsim.taxinet import MAX_STEER_DEG, TrueStateController, VisionController, build

B = 10.0  # KMWH half width [m]
RES = (64, 36)  # tiny images: the equivalence needs images, not good ones
COND = "evening-overcast"


@pytest.fixture(scope="module")
def sensor() -> Iterator[airsim.Sensor]:
    with airsim.Sensor("KMWH", resolution=RES) as s:
        yield s


@pytest.fixture(scope="module")
def vision() -> VisionController:
    """An untrained TinyTaxiNet with steering-sized outputs: its controls still depend on every image."""
    torch.manual_seed(0)
    net = build("tiny")
    net.set_output_normalisation([0.0, 0.0], [6.0, 15.0])
    net.set_input_normalisation(0.5, 0.1)  # features spread ~0.1: the output moves with the image
    return VisionController(net)


def _drive(env: TaxiEnv, policy: Any) -> tuple[np.ndarray, np.ndarray, list[dm_env.TimeStep]]:
    """One episode of ``policy(states, images)``: states (T, 3), controls (T - 1,), the time steps."""
    ts = env.reset()
    steps, states, controls = [ts], [env.state.copy()], []
    while not ts.last():
        obs = ts.observation
        image = obs["image"][None] if "image" in obs else None
        u = policy(obs["state"][None] if "state" in obs else None, image)
        ts = env.step(u)
        steps.append(ts)
        states.append(env.state.copy())
        controls.append(float(u[0]))
    return np.array(states), np.array(controls), steps


def _assert_follows(tr: rollout.Trajectories, n: int, states: np.ndarray, controls: np.ndarray) -> None:
    """The environment's episode is aircraft ``n`` of ``tr``: every state, every control, the failure step."""
    last = int(tr.last_index[n])
    assert len(states) == last + 1
    np.testing.assert_array_equal(states, tr.states[n, : last + 1])
    np.testing.assert_array_equal(controls, tr.controls[n, :last])


def test_a_vision_policy_through_the_environment_follows_its_rollout(
    sensor: airsim.Sensor, vision: VisionController
) -> None:
    starts = np.array([[0.5, 150.0, 5.0], [9.0, 120.0, 30.0]])  # one stays on for 2 s, one leaves
    failed, spread = [], []
    for (
        start
    ) in starts:  # one aircraft per run: a batch of other size sums the float32 matmul in another order
        tr = rollout.run(vision, "KMWH", COND, start[None], horizon=2.0, sensor=sensor, keep_frames=True)
        env = TaxiEnv("KMWH", COND, start=start, horizon_s=2.0, sensor=sensor)
        states, controls, steps = _drive(env, vision)
        _assert_follows(tr, 0, states, controls)
        assert tr.frames is not None
        frames = np.array([ts.observation["image"] for ts in steps[:-1]])
        np.testing.assert_array_equal(frames, tr.frames[0, : len(frames)])  # the images the policy saw
        assert (steps[-1].discount == 0.0) == tr.failed[0]
        failed.append(bool(tr.failed[0]))
        spread.append(float(np.ptp(controls)))
    assert failed == [False, True]
    assert spread[0] > 1e-3  # the images moved the controls: a real test


def test_the_true_state_controller_through_the_environment_follows_its_rollouts() -> None:
    env = TaxiEnv("KMWH", COND, seed=3, observe_image=False, observe_state=True)
    ctrl = TrueStateController()
    runs = [_drive(env, ctrl) for _ in range(6)]
    for start in ([9.0, 100.0, 30.0], [-9.5, 200.0, -28.0]):  # too close to an edge, heading out: they fail
        env.configure(start=start)
        runs.append(_drive(env, ctrl))
    tr = rollout.run(ctrl, "KMWH", COND, np.array([states[0] for states, _, _ in runs]), horizon=10.0)
    assert tr.failed[-2:].all() and not tr.failed.all()
    for n, (states, controls, steps) in enumerate(runs):
        _assert_follows(tr, n, states, controls)
        assert steps[-1].discount == (0.0 if tr.failed[n] else 1.0)
        assert sum(ts.reward for ts in steps[1:]) == (len(steps) - 2 if tr.failed[n] else 100)


def test_leaving_the_runway_terminates_the_episode_with_discount_zero() -> None:
    env = TaxiEnv(start=(8.0, 150.0, 20.0), observe_image=False, observe_state=True)
    first = env.reset()
    assert first.first() and first.reward is None and first.discount is None
    steps = [env.step([MAX_YAW_RATE])]  # a full left turn toward the left edge
    while not steps[-1].last() and len(steps) < 20:
        steps.append(env.step([MAX_YAW_RATE]))
    assert steps[-1].last() and steps[-1].step_type == dm_env.StepType.LAST
    assert steps[-1].discount == 0.0 and steps[-1].reward == 0.0 and abs(env.state[0]) >= B
    assert all(ts.mid() and ts.reward == 1.0 and ts.discount == 1.0 for ts in steps[:-1])
    assert env.step([0.0]).first()  # the dm_env contract: a step after the last one starts an episode


def test_the_horizon_truncates_the_episode_with_discount_one() -> None:
    env = TaxiEnv(start=(0.0, 150.0, 0.0), horizon_s=1.0, observe_image=False, observe_state=True)
    _, controls, steps = _drive(env, TrueStateController())
    assert len(controls) == 10 == env.n_steps and steps[-1].last()
    assert steps[-1].discount == 1.0 and steps[-1].reward == 1.0
    assert TaxiEnv(observe_image=False, observe_state=True).n_steps == 100  # 10 s of 0.1 s periods


def test_the_specs_describe_the_observations_and_the_actions(sensor: airsim.Sensor) -> None:
    env = TaxiEnv(sensor=sensor, observe_state=True)
    spec = env.observation_spec()
    assert set(spec) == {"image", "state"} and spec["image"].shape == (36, 64, 3)
    ts = env.reset()
    for step in (ts, env.step(np.zeros(1))):
        for key, s in spec.items():
            s.validate(step.observation[key])
    assert env.action_spec().shape == (1,) and env.action_spec().maximum == pytest.approx(0.4663, abs=1e-4)
    assert math.tan(math.radians(MAX_STEER_DEG)) == MAX_YAW_RATE  # the P-controller's limit
    steer = TaxiEnv(action="steering_deg", observe_image=False, observe_state=True).action_spec()
    assert (steer.minimum, steer.maximum) == (-MAX_STEER_DEG, MAX_STEER_DEG)
    assert set(TaxiEnv(observe_image=False, observe_state=True).observation_spec()) == {"state"}


def test_a_steering_action_is_the_yaw_rate_tan_phi_and_actions_are_clipped() -> None:
    kw: dict[str, Any] = {"start": (0.0, 150.0, 0.0), "observe_image": False, "observe_state": True}
    yaw, steer = TaxiEnv(**kw), TaxiEnv(action="steering_deg", **kw)
    yaw.reset()
    steer.reset()
    for phi in (10.0, -3.0, 40.0):  # 40 deg is clipped to 25 deg
        u = math.tan(math.radians(min(phi, MAX_STEER_DEG)))
        np.testing.assert_allclose(steer.step([phi]).observation["state"], yaw.step([u]).observation["state"])
    clipped, at_bound = TaxiEnv(**kw), TaxiEnv(**kw)
    clipped.reset()
    at_bound.reset()
    np.testing.assert_array_equal(
        clipped.step([5.0]).observation["state"], at_bound.step([MAX_YAW_RATE]).observation["state"]
    )


def test_the_same_seed_gives_the_same_starts_those_of_the_rollouts_stage() -> None:
    def starts(env: TaxiEnv, n: int = 5) -> np.ndarray:
        return np.array([env.reset().observation["state"] for _ in range(n)])

    kw: dict[str, Any] = {"observe_image": False, "observe_state": True}
    a, b = TaxiEnv(seed=7, **kw), TaxiEnv(seed=7, **kw)
    first = starts(a)
    np.testing.assert_array_equal(first, starts(b))
    stage = np.random.default_rng(7).uniform(
        [-B, 100, -30], [B, 250, 30], size=(5, 3)
    )  # tools/stages/rollouts
    np.testing.assert_array_equal(first, stage)
    assert not np.array_equal(first, starts(TaxiEnv(seed=8, **kw)))
    a.configure(seed=7)
    np.testing.assert_array_equal(starts(a), first)
    a.configure(start=(1.0, 120.0, 2.0))
    np.testing.assert_array_equal(starts(a, 2), [[1.0, 120.0, 2.0]] * 2)
    a.configure(start="random")
    assert not np.array_equal(starts(a, 1)[0], [1.0, 120.0, 2.0])


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"runway": "KXYZ"}, "'KXYZ'"),
        ({"condition": "noon-foggy"}, "'noon-foggy'"),
        ({"start": (12.0, 150.0, 0.0)}, "px = 12"),
        ({"start": (-10.0, 150.0, 0.0)}, "px = -10"),
        ({"start": (1.0, 150.0)}, "[1.0, 150.0]"),
        ({"start": (1.0, math.nan, 0.0)}, "nan"),
        ({"horizon_s": 0.0}, "got 0.0"),
        ({"speed_mps": -1.0}, "got -1.0"),
        ({"action": "thrust"}, "'thrust'"),
        ({"observe_state": False}, "both False"),
    ],
)
def test_bad_arguments_are_one_line_input_errors_naming_the_value(kwargs: dict[str, Any], named: str) -> None:
    with pytest.raises(InputError) as err:
        TaxiEnv(**{"observe_image": False, "observe_state": True, **kwargs})
    assert named in str(err.value) and "\n" not in str(err.value)


def test_a_bad_action_or_start_later_is_a_one_line_input_error() -> None:
    env = TaxiEnv(start=(0.0, 150.0, 0.0), observe_image=False, observe_state=True)
    env.reset()
    for action, named in (([0.1, 0.2], "[0.1, 0.2]"), ([math.inf], "inf")):
        with pytest.raises(InputError, match=named.replace("[", r"\[").replace("]", r"\]")):
            env.step(action)
    with pytest.raises(InputError, match="px = 11"):
        env.configure(start=(11.0, 150.0, 0.0))
    with pytest.raises(InputError, match="'dusk'"):
        env.configure(condition="dusk")


def test_passing_the_runways_far_end_truncates_the_episode_whatever_the_horizon() -> None:
    env = TaxiEnv(start=(0.0, 1400.0, 0.0), horizon_s=1e6, observe_image=False, observe_state=True)
    ts, steps = env.reset(), 0
    while not ts.last() and steps < 1000:  # the old task ran 176,990 steps, to py = 88.6 km
        ts = env.step([0.0])
        steps += 1
    assert ts.last() and ts.discount == 1.0 and ts.reward == 1.0  # a truncation: it has not failed
    assert steps == 200 and 1500.0 <= env.state[1] < 1500.5  # 100 m at 5 m/s in 0.1 s steps
    assert env.step([0.0]).first()
    with pytest.raises(InputError, match="far end, py < 1500 m; got py = 1500"):
        env.configure(start=(0.0, 1500.0, 0.0))


@pytest.mark.parametrize(
    ("action", "named"),
    [
        ("0.1", "got a str: '0.1'"),
        (b"0.1", "got a bytes"),
        ({"u": 0.1}, "got a dict"),
        (0.1 + 0j, "complex128"),
        (np.array([0.1 + 0.2j]), "complex128"),
        (True, "bool"),
        ([np.True_], "bool"),
        (["0.1"], "<U3"),
        (None, "object None"),
        ([[0.1]], "shape (1, 1)"),
        ([0.1, [0.2]], "[0.1, [0.2]]"),
        (np.array([math.nan]), "[nan]"),
    ],
)
def test_an_action_that_is_not_one_real_finite_number_is_refused_in_one_line(action: Any, named: str) -> None:
    env = TaxiEnv(start=(0.0, 150.0, 0.0), observe_image=False, observe_state=True)
    env.reset()
    with pytest.raises(InputError) as err:
        env.step(action)
    assert named in str(err.value) and "\n" not in str(err.value) and "`action` must be" in str(err.value)
    assert env.state.tolist() == [0.0, 150.0, 0.0] and env.step_count == 0  # nothing was taken
    for fine in (0.1, np.float32(0.1), [0], np.array([1], np.int64), torch.tensor([0.1])):
        env.step(fine)  # real numbers of any float or integer type


def test_reset_or_step_after_close_is_a_clear_error(sensor: airsim.Sensor) -> None:
    for env in (
        TaxiEnv(observe_image=False, observe_state=True),
        TaxiEnv(sensor=sensor),  # a shared sensor: close leaves it to its owner
        TaxiEnv(resolution=RES),  # its own sensor: close releases it
    ):
        env.reset()
        env.close()
        env.close()  # again: nothing to do
        for call, args in ((env.step, ([0.0],)), (env.reset, ())):
            with pytest.raises(EnvironmentClosed, match="closed") as err:
                call(*args)
            assert not isinstance(err.value, AssertionError) and "\n" not in str(err.value)
    assert sensor.render_batch(np.array([[0.0, 150.0, 0.0]]), COND).shape == (1, 36, 64, 3)


@pytest.mark.filterwarnings("ignore:.*Box observation space m:UserWarning")  # the state is unbounded
def test_the_gymnasium_adapter_wraps_the_same_core() -> None:
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    env = airsim.env.GymTaxiEnv(observe_image=False, observe_state=True)  # the lazy export: airsim.loop.env
    assert isinstance(env, gymnasium.Env)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=1, options={"start": (8.0, 150.0, 20.0), "condition": "night-clear"})
    assert (
        obs["state"].tolist() == [8.0, 150.0, 20.0]
        and info["step"] == 0
        and env.core.condition == airsim.condition("night-clear")
    )
    done = env.step(np.array([MAX_YAW_RATE]))
    while not (done[2] or done[3]):
        done = env.step(np.array([MAX_YAW_RATE]))
    assert done[2:4] == (True, False) and done[1] == 0.0 and done[4]["step"] < 20
    with pytest.raises(InputError, match="'speed'"):
        env.reset(options={"speed": 3.0})
    env.reset(options={"start": (0.0, 150.0, 0.0)})
    truncated = [env.step(np.zeros(1)) for _ in range(100)][-1]
    assert truncated[2:4] == (False, True)
    env.close()
    for call in (lambda: env.step(np.zeros(1)), env.reset):
        with pytest.raises(EnvironmentClosed, match="closed"):
            call()


class TestTheEnvironmentKeepsTheDmEnvContract(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's own conformance tests, with images, over action sequences that reach an episode's end."""

    sensor: airsim.Sensor

    @classmethod
    def setUpClass(cls) -> None:
        super().setUpClass()
        cls.sensor = airsim.Sensor("KMWH", resolution=RES)

    @classmethod
    def tearDownClass(cls) -> None:
        cls.sensor.close()
        super().tearDownClass()

    def make_object_under_test(self) -> TaxiEnv:
        return TaxiEnv("KMWH", COND, seed=0, horizon_s=3.0, sensor=self.sensor, observe_state=True)

    def make_action_sequence(self) -> Iterator[np.ndarray]:
        for k in range(70):  # 3 s = 30 steps: at least two episodes end, by the horizon or off the runway
            yield np.array([MAX_YAW_RATE if k % 2 else -MAX_YAW_RATE])


@pytest.mark.filterwarnings("ignore:.*Box observation space m:UserWarning")  # the state is unbounded
def test_gymnasium_makes_the_registered_id_and_renders_the_camera_as_rgb_array() -> None:
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import airsim.loop.env  # noqa: F401  (registers the id)

    env = gymnasium.make("RunwayTaxi-v0", render_mode="rgb_array", resolution=RES, observe_state=True)
    assert env.metadata["render_modes"] == ["rgb_array"] and env.render_mode == "rgb_array"
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (36, 64, 3) and frame.dtype == np.uint8 and (frame == obs["image"]).all()
    obs, *_ = env.step(np.zeros(1))
    assert (env.render() == obs["image"]).all()  # the frame follows the state
    with airsim.Sensor("KMWH", resolution=RES) as s:  # the image of the state the env is in
        assert (env.render() == s.render_batch(obs["state"][None], "morning-clear")[0]).all()
    env.close()
    states_only = gymnasium.make("airsim.loop.env:RunwayTaxi-v0", render_mode="rgb_array", resolution=RES,
                                 observe_image=False, observe_state=True)  # fmt: skip
    check_env(states_only.unwrapped)  # the render check included
    states_only.reset(seed=0)
    assert states_only.render().shape == (36, 64, 3)
    states_only.close()
    with pytest.raises(InputError, match="`render_mode` must be one of rgb_array"):
        airsim.loop.env.GymTaxiEnv(render_mode="ansi", observe_image=False, observe_state=True)


def test_the_gym_draws_its_starts_from_its_seeded_np_random() -> None:
    pytest.importorskip("gymnasium")

    env = airsim.loop.env.GymTaxiEnv(observe_image=False, observe_state=True)
    first = env.reset(seed=3)[0]["state"]
    again = env.reset(seed=3)[0]["state"]
    then = env.reset()[0]["state"]  # no seed: the same generator, drawn further
    assert first.tolist() == again.tolist() and then.tolist() != first.tolist()
    expected = np.random.default_rng(3)  # gymnasium seeds np_random with numpy's default generator
    assert isinstance(env.np_random, np.random.Generator)
    assert first.tolist() == expected.uniform([-B, 100, -30], [B, 250, 30]).tolist()
    other = airsim.loop.env.GymTaxiEnv(observe_image=False, observe_state=True)
    assert other.reset(seed=3)[0]["state"].tolist() == first.tolist()  # reproducible across instances
    env.np_random = np.random.default_rng(99)  # gymnasium's documented way to hand an env its generator
    drawn = env.reset()[0]["state"]
    assert drawn.tolist() == np.random.default_rng(99).uniform([-B, 100, -30], [B, 250, 30]).tolist()
