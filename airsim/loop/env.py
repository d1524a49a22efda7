"""The taxiing task as a ``dm_env`` environment: one aircraft, the wing camera, the exact taxi dynamics.

``TaxiEnv`` is one aircraft of ``airsim.loop.rollout.run``, stepped by the caller: each step holds
the action for ``dt = dynamics.CONTROL_PERIOD_S`` (0.1 s), integrates it exactly with
``dynamics.step`` at the episode's speed, and renders the new state with the same
``Sensor`` (seeded noise included), so a policy driven through the environment follows the
trajectory ``rollout.run`` gives it from the same start, state for state.

- Observation: a dict; ``"image"`` (H, W, 3) uint8, the wing-camera image of the current
  state under the episode's condition (``observe_image``, default on), and ``"state"`` (3,)
  float64 ``(px [m], py [m], theta [deg])`` (``observe_state``, default off).
- Action: (1,) float64, the yaw rate ``u`` [rad/s] that ``rollout.run`` integrates, in
  ``[-tan 25 deg, tan 25 deg] = [-0.466, 0.466]`` (the P-controller's steering limit, ``u =
  tan(phi)`` with ``v / L = 1``); or, with ``action="steering_deg"``, the steering angle
  ``phi`` [deg] in ``[-25, 25]``, turned into ``u = tan(phi)`` as the P-controller does.
  Actions outside the bounds are clipped to them (as MuJoCo clamps a limited control). An
  action must be one real, finite number (a float or an integer, a scalar or shape (1,)):
  strings, dicts, booleans and complex numbers are an ``InputError`` in one line, never
  converted.
- Reward: 1.0 for each step that ends on the runway (``|px| < B``), 0.0 for the step that
  leaves it: the return counts the control periods survived, which is the workbench's safety
  property (reaching the failure set ``|px| >= B`` within the horizon); the margin
  ``l(x) = B - |px|`` would also reward centreline tracking, which the task does not ask for.
- Termination: a step that ends with ``|px| >= B`` ends the episode (``dm_env.termination``,
  discount 0); the horizon (default 10 s = 100 steps, counted as in ``rollout.run``) ends it
  otherwise (``dm_env.truncation``, discount 1), and so does passing the runway's far end
  ``py >= length_m`` (a truncation too, reward 1: the aircraft has not failed, but there is no
  runway left to taxi on). A ``step`` after the last one, or on a fresh environment, starts a
  new episode and ignores its action (the ``dm_env`` contract). After ``close`` (which may be
  called again), ``reset`` and ``step`` raise ``EnvironmentClosed``.

The runway is fixed at construction (the sensor holds its compiled scene); the condition
and the start are fixed per episode and can be changed for the next one with ``configure``.
Starts are fixed or drawn from ``numpy.random.default_rng(seed)``, uniform over the initially
safe states ``|px| < B``, ``py`` in [100, 250] m, ``theta`` in [-30, 30] deg: the first ``n``
draws of a seed are the ``n`` starts of the rollouts stage with that seed.

``GymTaxiEnv`` (this module's attribute, built on first use; needs ``gymnasium``) wraps the
same core as a ``gymnasium.Env``: ``reset(seed=, options={"condition": ..., "start": ...})``,
its random starts drawn from the gym's seeded ``np_random``, and ``render_mode="rgb_array"``
(``render()`` is the wing-camera image of the current state). Importing this module registers
it as ``"RunwayTaxi-v0"`` where gymnasium is installed (gymnasium >= 1.0 reads no plugin entry
points), so ``gymnasium.make("airsim.loop.env:RunwayTaxi-v0", ...)`` works without an import first,
and ``gymnasium.make("RunwayTaxi-v0", ...)`` after ``import airsim.loop.env``.
"""

from __future__ import annotations

import functools
from typing import Any, Literal

import dm_env
import numpy as np
from dm_env import specs

from airsim.camera.sensor import Sensor
from airsim.infra import defaults
from airsim.infra.errors import InputError, MissingExtra, WorkbenchError
from airsim.loop import dynamics
from airsim.loop.env_inputs import (
    Start,
    checked_action,
    checked_action_kind,
    checked_speed,
    checked_start,
    horizon_steps,
)
from airsim.world import conditions as environment
from airsim.world import runways as runway_specs
from airsim.world.conditions import Condition
from airsim.world.runways import RunwaySpec

MAX_STEER_DEG = 25.0  # = airsim.taxinet.MAX_STEER_DEG (not imported from there: that imports torch)
MAX_YAW_RATE = float(np.tan(np.deg2rad(MAX_STEER_DEG)))  # 0.466 rad/s, the P-controller's largest |u|
START_PY_M = (100.0, 250.0)  # down-track range of the random starts (the paper's)
START_THETA_DEG = (-30.0, 30.0)  # heading range of the random starts


class EnvironmentClosed(WorkbenchError, RuntimeError):
    """``reset`` or ``step`` of an environment after its ``close``."""


class TaxiEnv(dm_env.Environment):
    """One aircraft taxiing on ``runway`` under ``condition``, seen by its wing camera (see the module)."""

    def __init__(
        self,
        runway: str | RunwaySpec = defaults.RUNWAY,
        condition: str | Condition = "morning-clear",
        *,
        start: Start | None = None,
        seed: int | None = 0,
        horizon_s: float = 10.0,
        speed_mps: float = dynamics.SPEED_MPS,
        action: Literal["yaw_rate", "steering_deg"] = "yaw_rate",
        observe_image: bool = True,
        observe_state: bool = False,
        resolution: tuple[int, int] | None = None,
        sensor: Sensor | None = None,
    ) -> None:
        self.runway = runway if isinstance(runway, RunwaySpec) else runway_specs.runway(runway)
        self.half_width_m = self.runway.half_width_m
        self.dt = dynamics.CONTROL_PERIOD_S
        self.n_steps = horizon_steps(horizon_s, self.dt)
        self.speed_mps = checked_speed(speed_mps)
        self.action_kind = checked_action_kind(action)
        if not (observe_image or observe_state):
            raise InputError("`observe_image` or `observe_state` must be True; got both False.")
        self.observe_image, self.observe_state = bool(observe_image), bool(observe_state)
        self._condition = environment.condition(condition)
        self._start = None if start is None else checked_start(start, self.runway)
        self._rng = np.random.default_rng(seed)
        self.sensor, self._own_sensor = _sensor_for(self.runway, sensor, resolution, self.observe_image)
        self.resolution = self.sensor.resolution if self.sensor is not None else None  # (W, H) [px]
        self.condition = self._condition  # the current episode's condition
        self.state = np.full(3, np.nan)  # the current state (px [m], py [m], theta [deg])
        self.step_count = 0  # control steps taken in the current episode
        self.needs_reset = True  # True before the first episode and after the last step of one
        self.closed = False  # True after ``close``: no more episodes

    def configure(
        self,
        *,
        condition: str | Condition | None = None,
        start: Start | Literal["random"] | None = None,
        seed: int | np.random.Generator | None = None,
    ) -> None:
        """Set what the next ``reset`` uses (None leaves a setting as it is; ``start="random"`` draws again).

        ``seed`` reseeds the random starts; a ``numpy`` Generator is drawn from as it is (the gym's ``np_random``).
        """
        if condition is not None:
            self._condition = environment.condition(condition)
        if isinstance(start, str) and start == "random":
            self._start = None
        elif start is not None:
            self._start = checked_start(start, self.runway)
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def reset(self) -> dm_env.TimeStep:
        """Start an episode at the configured (or a freshly drawn) start under the configured condition."""
        self.check_open("reset")
        self.condition = self._condition
        self.state = self._draw_start() if self._start is None else self._start.copy()
        self.step_count = 0
        self.needs_reset = False
        return dm_env.restart(self._observe())

    def step(self, action: Any) -> dm_env.TimeStep:
        """Hold ``action`` for one control period, integrate it exactly, and observe the new state."""
        self.check_open("step")
        if self.needs_reset:
            return self.reset()
        u = self.yaw_rate(action)  # (1,)
        x = dynamics.step(self.state[None], u, self.dt, np.full(1, self.speed_mps))  # (1, 3)
        self.state = x[0]
        self.step_count += 1
        if bool(dynamics.failed(x, self.half_width_m)[0]):
            self.needs_reset = True
            return dm_env.termination(0.0, self._observe())
        if self.step_count >= self.n_steps or self.state[1] >= self.runway.length_m:  # horizon or far end
            self.needs_reset = True
            return dm_env.truncation(1.0, self._observe())
        return dm_env.transition(1.0, self._observe())

    def yaw_rate(self, action: Any) -> np.ndarray:
        """The yaw rate u (1,) [rad/s] that ``action`` commands: clipped to the bounds, then converted."""
        a = checked_action(action)  # (1,) float64
        spec = self.action_spec()
        a = np.clip(a, spec.minimum, spec.maximum)
        return a if self.action_kind == "yaw_rate" else np.tan(np.deg2rad(a))

    def observation_spec(self) -> dict[str, specs.Array]:
        """``{"image": (H, W, 3) uint8, "state": (3,) float64}``, each key only where it is observed."""
        out: dict[str, specs.Array] = {}
        if self.observe_image and self.resolution is not None:
            w, h = self.resolution
            out["image"] = specs.BoundedArray((h, w, 3), np.uint8, 0, 255, name="image")
        if self.observe_state:
            out["state"] = specs.Array((3,), np.float64, name="state")
        return out

    def action_spec(self) -> specs.BoundedArray:
        """(1,) float64 yaw rate [rad/s] in +-tan(25 deg), or steering angle [deg] in +-25."""
        if self.action_kind == "yaw_rate":
            return specs.BoundedArray((1,), np.float64, -MAX_YAW_RATE, MAX_YAW_RATE, name="yaw_rate_rad_s")
        return specs.BoundedArray((1,), np.float64, -MAX_STEER_DEG, MAX_STEER_DEG, name="steering_deg")

    def close(self) -> None:
        """End the environment: release the sensor's renderer if it built it; ``reset``/``step`` then raise."""
        self.closed = True
        if self._own_sensor and self.sensor is not None:
            self.sensor.close()
            self.sensor = None

    def check_open(self, call: str) -> None:
        """Raise ``EnvironmentClosed`` naming ``call`` once the environment is closed."""
        if self.closed:
            raise EnvironmentClosed(
                f"`{call}` must be called before `close`; this environment is closed (make a new one)."
            )

    def _draw_start(self) -> np.ndarray:
        """A start uniform over the safe states |px| < B, py in START_PY_M, theta in START_THETA_DEG."""
        B = self.half_width_m
        lo, hi = [-B, START_PY_M[0], START_THETA_DEG[0]], [B, START_PY_M[1], START_THETA_DEG[1]]
        while True:  # px = -B exactly is in the failure set: draw again (probability ~0)
            x = self._rng.uniform(lo, hi)
            if not dynamics.failed(x, B):
                return np.asarray(x, np.float64)

    def _observe(self) -> dict[str, np.ndarray]:
        """The observation of the current state: its image and/or a copy of it."""
        obs: dict[str, np.ndarray] = {}
        if self.observe_image:
            assert self.sensor is not None, "the environment is closed"
            obs["image"] = self.sensor.render_batch(self.state[None], self.condition)[0]
        if self.observe_state:
            obs["state"] = self.state.copy()
        return obs


def _sensor_for(
    spec: RunwaySpec, sensor: Sensor | None, resolution: tuple[int, int] | None, observe_image: bool
) -> tuple[Sensor | None, bool]:
    """The sensor to render with and whether the environment owns it (built here, closed by ``close``)."""
    if sensor is not None:
        if sensor.scene.runway.name != spec.name:
            raise InputError(
                f"`sensor` must render runway {spec.name}; got a sensor of {sensor.scene.runway.name}."
            )
        return sensor, False
    if not observe_image:
        return None, False
    return Sensor(spec, resolution=resolution), True


GYM_ID = "RunwayTaxi-v0"  # the Gymnasium id of GymTaxiEnv
RENDER_MODES = ("rgb_array",)


def register_gym() -> bool:
    """Register ``GymTaxiEnv`` as ``GYM_ID`` in gymnasium's registry (once); False where gymnasium is absent."""
    try:
        import gymnasium
    except ImportError:
        return False
    if GYM_ID not in gymnasium.registry:
        gymnasium.register(id=GYM_ID, entry_point="airsim.loop.env:GymTaxiEnv")
    return True


def __getattr__(name: str) -> Any:
    """``GymTaxiEnv`` on first use: only the adapter needs gymnasium, an optional dependency."""
    if name == "GymTaxiEnv":
        return _gym_taxi_env()
    raise AttributeError(f"module 'airsim.loop.env' has no attribute {name!r}")


def _gym_space(spec: specs.Array) -> Any:
    """The ``gymnasium.spaces.Box`` of a dm_env array spec (unbounded where the spec has no bounds)."""
    from gymnasium import spaces

    if isinstance(spec, specs.BoundedArray):
        low, high = (np.broadcast_to(b, spec.shape) for b in (spec.minimum, spec.maximum))
        return spaces.Box(low, high, spec.shape, spec.dtype)
    return spaces.Box(-np.inf, np.inf, spec.shape, spec.dtype)


class _GymTaxiSteps:
    """The steps, renders and close of ``GymTaxiEnv`` over its ``TaxiEnv`` core; mixed into the gymnasium class on
    first use (``_gym_taxi_env``), so that importing this module needs no gymnasium."""

    render_mode: str | None
    core: TaxiEnv
    _camera: Sensor | None  # renders for `render` when the observation has no image
    _frame: np.ndarray | None  # the current state's image, once rendered

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One control period: ``(observation, reward, terminated, truncated, info)``."""
        self.core.check_open("step")
        if self.core.needs_reset:
            raise InputError("`step` must follow `reset`; the episode has ended or not begun.")
        ts = self.core.step(action)
        terminated = ts.last() and ts.discount == 0.0
        obs = self._observed(ts)
        return obs, float(ts.reward), terminated, ts.last() and not terminated, self._info()

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: the wing-camera image (H, W, 3) uint8 of the current state."""
        if self.render_mode is None:
            return None
        self.core.check_open("render")
        if self._frame is None:
            camera = self._camera or self.core.sensor
            assert camera is not None, "rgb_array rendering has a sensor"
            self._frame = camera.render_batch(self.core.state[None], self.core.condition)[0]
        return self._frame.copy()

    def close(self) -> None:
        self.core.close()
        if self._camera is not None:
            self._camera.close()
            self._camera = None

    def _observed(self, ts: dm_env.TimeStep) -> dict[str, np.ndarray]:
        """The observation of a time step; its image, where it has one, is also the frame `render` returns."""
        self._frame = ts.observation.get("image")
        return ts.observation  # type: ignore[no-any-return]

    def _info(self) -> dict[str, Any]:
        return {"state": self.core.state.copy(), "step": self.core.step_count}


def _require_gymnasium() -> None:
    """Nothing where ``gymnasium`` imports; else a one-line error that names the extra to install."""
    try:
        import gymnasium  # noqa: F401
    except ImportError:
        raise MissingExtra(
            "`airsim.loop.env.GymTaxiEnv` needs gymnasium: pip install 'gymnasium>=1.0,<2'."
        ) from None


@functools.cache
def _gym_taxi_env() -> type[Any]:
    """The Gymnasium adapter class; defined on first use so that importing this module needs no gymnasium."""
    _require_gymnasium()
    import gymnasium
    from gymnasium import spaces

    class GymTaxiEnv(_GymTaxiSteps, gymnasium.Env[dict[str, Any], np.ndarray]):
        """``TaxiEnv(**kwargs)`` as a ``gymnasium.Env``; ``reset(options=)`` takes ``condition`` and ``start``."""

        # gymnasium's own convention: a class attribute; one frame per control period
        metadata: dict[str, Any] = {  # noqa: RUF012
            "render_modes": list(RENDER_MODES),
            "render_fps": round(1 / dynamics.CONTROL_PERIOD_S),
        }

        def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
            if render_mode is not None and render_mode not in RENDER_MODES:
                raise InputError(
                    f"`render_mode` must be one of {', '.join(RENDER_MODES)} or None; got {render_mode!r}."
                )
            self.render_mode = render_mode
            self.core = TaxiEnv(**kwargs)
            self._camera = None
            if render_mode == "rgb_array" and self.core.sensor is None:
                self._camera = Sensor(self.core.runway, resolution=kwargs.get("resolution"))
            self._frame = None
            self.observation_space = spaces.Dict(
                {k: _gym_space(s) for k, s in self.core.observation_spec().items()}
            )
            self.action_space = _gym_space(self.core.action_spec())

        def reset(
            self, *, seed: int | None = None, options: dict[str, Any] | None = None
        ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
            """Start an episode; ``seed`` reseeds the starts, ``options`` may set ``condition`` and ``start``."""
            super().reset(seed=seed)
            opts = dict(options or {})
            unknown = sorted(set(opts) - {"condition", "start"})
            if unknown:
                raise InputError(f"`options` may hold 'condition' and 'start'; got {unknown[0]!r}.")
            self.core.configure(seed=self.np_random, **opts)  # random starts come from the gym's generator
            return self._observed(self.core.reset()), self._info()

    return GymTaxiEnv


register_gym()  # gymnasium's convention for third-party ids: `import airsim.loop.env`, then make it
