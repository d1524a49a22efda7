"""The simulator: runways, conditions, the scene and the wing-camera sensor S(x, d)."""

from airsim import gl

gl.select_backend()  # must precede the first `import mujoco`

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
    "runway",
    "runways",
]
