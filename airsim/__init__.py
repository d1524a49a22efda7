"""The simulator: runways, conditions, the scene and the wing-camera sensor S(x, d)."""

from airsim import gl

gl.select_backend()  # must precede the first `import mujoco`

import importlib  # noqa: E402
from types import ModuleType  # noqa: E402

from airsim import dynamics, rollout  # noqa: E402
from airsim.camera import CameraConfig  # noqa: E402
from airsim.environment import (  # noqa: E402
    Condition,
    condition,
    conditions,  # noqa: E402
)
from airsim.runway_specs import (  # noqa: E402
    RunwaySpec,
    runway,
    runways,  # noqa: E402
)
from airsim.sensor import Sensor  # noqa: E402

__all__ = [
    "CameraConfig",
    "Condition",
    "RunwaySpec",
    "Sensor",
    "condition",
    "conditions",
    "dynamics",
    "rollout",
    "runway",
    "runways",
    "taxinet",
]

_LAZY = ("taxinet", "env")  # import torch and dm_env: loaded on first use


def __getattr__(name: str) -> ModuleType:
    if name in _LAZY:
        return importlib.import_module(f"airsim.{name}")
    raise AttributeError(f"module 'airsim' has no attribute {name!r}")
