"""Rollouts of the VBC and of the pipelines from shared starts: their failures, and paths the pipeline saves.

Every policy flies from the same starts on the same renderer (vision in the loop), so their
failure counts differ by the policy only (paper Fig. 10g-h).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from safety.mitigation.results import FailureComparison, SavedPaths

if TYPE_CHECKING:
    from airsim import Sensor
    from reachability import Tube

PATHS = ("vbc", "pipeline_gps", "pipeline_speed")  # the saved paths' names, for the policies in this order


def shared_starts(half_width_m: float, n: int, seed: int) -> np.ndarray:
    """``n`` uniform starts (n, 3) [m, m, deg] across the runway (``|px| < B``, py 100-250 m, theta +-30 deg)."""
    B = half_width_m
    rng = np.random.default_rng(seed + 1)
    return rng.uniform([-B, 100.0, -30.0], [B, 250.0, 30.0], size=(n, 3))


def compare_failures(
    policies: Mapping[str, Any], sensor: Sensor, conds: list[str], starts: np.ndarray, horizon_s: float
) -> FailureComparison:
    """Closed-loop failures of every policy from the same ``starts`` (n, 3), per condition; for the policies
    that flag frames (the pipelines), the share of live frames flagged."""
    from airsim.loop import rollout

    failures: dict[str, dict[str, int]] = {name: {} for name in policies}
    flagged: dict[str, dict[str, float]] = {}
    for c in conds:
        for name, pol in policies.items():
            traj = rollout.run(pol, sensor.scene.runway.name, c, starts, horizon=horizon_s, sensor=sensor)
            failures[name][c] = int(traj.failed.sum())
            if traj.flags is not None:
                flagged.setdefault(name, {})[c] = float(traj.flags[traj.alive].mean())
    return FailureComparison(starts, failures, flagged)


def saved_paths(
    policies: Mapping[str, Any], base: Tube, ptube: Tube, sensor: Sensor, show: str, seed: int, out: Path
) -> SavedPaths:
    """Paths of each policy (in ``PATHS`` order) from up to 4 starts the pipeline saves at ``show``: inside the
    VBC's tube and outside the pipeline's, at py = SLICE_PY_M; each saved to ``out/paths_<name>``."""
    from airsim.loop import rollout
    from reachability.sets import starts_between

    x0 = starts_between(ptube, base, show, 4, seed)
    trajectories, folders = {}, {}
    if len(x0):
        for name, pol in zip(PATHS, policies.values(), strict=True):
            traj = rollout.run(
                pol, sensor.scene.runway.name, show, x0, horizon=base.domain.horizon_s, sensor=sensor
            )
            folders[name] = out / f"paths_{name}"
            traj.save(folders[name], overwrite=True)  # the evaluation's own folder
            trajectories[name] = traj
    return SavedPaths(show, trajectories, folders)
