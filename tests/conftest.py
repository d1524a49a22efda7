"""Shared fixtures: a private texture cache, and sensors reused across tests (scene builds cost ~1 s)."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from collections.abc import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
if "WORKBENCH_CACHE" not in os.environ:  # a private cache (~200 MB of textures), removed at exit
    os.environ["WORKBENCH_CACHE"] = tempfile.mkdtemp(prefix="workbench-cache-")
    atexit.register(shutil.rmtree, os.environ["WORKBENCH_CACHE"], ignore_errors=True)

import airsim  # noqa: E402

SMALL = (180, 100)


def _sensor_pool(camera: airsim.CameraConfig) -> Iterator[dict[str, airsim.Sensor]]:
    """Sensors with ``camera``, one per runway, built on first use and closed at the end."""
    pool: dict[str, airsim.Sensor] = {}

    class _Lazy(dict):  # type: ignore[type-arg]
        def __missing__(self, name: str) -> airsim.Sensor:
            pool[name] = airsim.Sensor(name, camera=camera)
            self[name] = pool[name]
            return pool[name]

    yield _Lazy()
    for s in pool.values():
        s.close()


@pytest.fixture(scope="session")
def sensors() -> Iterator[dict[str, airsim.Sensor]]:
    """One small sensor per runway with the default camera."""
    yield from _sensor_pool(airsim.CameraConfig(resolution=SMALL))


@pytest.fixture(scope="session")
def linear_sensors() -> Iterator[dict[str, airsim.Sensor]]:
    """Like ``sensors``, but with fixed exposure and no noise: the scene's own light, as a linear camera sees it."""
    from airsim.camera.imaging import Imaging

    yield from _sensor_pool(airsim.CameraConfig(resolution=SMALL, imaging=Imaging(exposure="fixed", noise=0)))
