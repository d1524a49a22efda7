"""The simulator: runways, conditions, the scene and the wing-camera sensor S(x, d)."""

from airsim.camera import gl

gl.select_backend()  # must precede the first `import mujoco`

import importlib  # noqa: E402
from types import ModuleType  # noqa: E402

from airsim.camera.config import CameraConfig  # noqa: E402
from airsim.camera.sensor import Sensor  # noqa: E402
from airsim.loop import dynamics, rollout  # noqa: E402
from airsim.world.conditions import (  # noqa: E402
    Condition,
    condition,
    conditions,  # noqa: E402
)
from airsim.world.runways import (  # noqa: E402
    RunwaySpec,
    runway,
    runways,  # noqa: E402
)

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

_LAZY = {"taxinet": "airsim.taxinet", "env": "airsim.loop.env"}  # torch and dm_env: loaded on first use


def __getattr__(name: str) -> ModuleType:
    if name in _LAZY:
        return importlib.import_module(_LAZY[name])
    raise AttributeError(f"module 'airsim' has no attribute {name!r}")
