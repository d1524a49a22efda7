"""The control rate of the VBC alone and of the pipeline, measured in closed loop (paper: 33 vs 25 Hz)."""

from __future__ import annotations

import time
from typing import Any, TypedDict

import numpy as np

from airsim.infra.errors import InputError
from airsim.loop import dynamics
from safety.mitigation.fallback import GPSFallback
from safety.mitigation.pipeline import Detector, SafetyPipeline


class ControlRate(TypedDict):
    """Closed-loop steps per second of one aircraft: the VBC's, the pipeline's (medians), and their ratio (the
    median of the repeats' paired ratios, with their quartiles: a repeat times both, one after the other)."""

    vbc_hz: float
    pipeline_hz: float
    ratio: float
    ratio_q25: float
    ratio_q75: float
    repeats: int


def control_rate(
    controller: Any,
    detector: Detector,
    runway: str,
    condition: str,
    frames: int = 150,
    repeats: int = 15,
    start: np.ndarray | None = None,
) -> ControlRate:
    """Measured closed-loop steps per second of one aircraft (render + decide) for the VBC and the pipeline.

    Both fly from ``start`` (1, 3) (default ``(1 m, SLICE_PY_M, 2 deg)``) on one renderer and one torch
    thread, in interleaved repeats (alternating which goes first); the rate is the steps flown over the
    wall time of the whole loop, never a sum of component latencies. The ratio is the median of the
    repeats' paired ratios: a pair is timed within a second, so a slow spell of a shared machine moves
    both of its runs (a ratio of medians over 3 repeats moved 0.66-1.04x between quickstart runs).
    """
    import torch

    from airsim import Sensor
    from airsim.loop import rollout
    from reachability.domain import SLICE_PY_M

    if frames < 1 or repeats < 1:
        raise InputError(f"`frames` and `repeats` must be >= 1; got {frames}, {repeats}.")
    pipe = SafetyPipeline(controller, detector, GPSFallback())
    x0 = np.array([[1.0, SLICE_PY_M, 2.0]]) if start is None else np.asarray(start, np.float64)
    horizon = frames * dynamics.CONTROL_PERIOD_S
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    sensor = Sensor(runway)
    hz: dict[str, list[float]] = {"vbc": [], "pipeline": []}
    try:
        rollout.run(controller, runway, condition, x0, horizon=0.5, sensor=sensor)  # warm up
        for r in range(repeats):
            order = (("vbc", controller), ("pipeline", pipe))
            for name, pol in order if r % 2 == 0 else order[::-1]:
                t0 = time.perf_counter()
                traj = rollout.run(pol, runway, condition, x0, horizon=horizon, sensor=sensor)
                steps = int(np.isfinite(traj.controls).sum())
                hz[name].append(steps / (time.perf_counter() - t0))
    finally:
        sensor.close()
        torch.set_num_threads(before)
    vbc, pipeline = float(np.median(hz["vbc"])), float(np.median(hz["pipeline"]))
    pairs = np.array(hz["pipeline"]) / np.array(hz["vbc"])
    q25, q50, q75 = (float(q) for q in np.quantile(pairs, [0.25, 0.5, 0.75]))
    return ControlRate(
        vbc_hz=vbc, pipeline_hz=pipeline, ratio=q50, ratio_q25=q25, ratio_q75=q75, repeats=repeats
    )
