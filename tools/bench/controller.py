"""Controller and closed-loop benchmark: vision-in-the-loop aircraft-steps/s beside the bare render rate
(same run, same states), true-state rollout state-steps/s, and controller inference time per image.

Every loop and every bare render starts from a fresh sensor, so each pays the same first-heading
shadow costs (a heading seen before reuses its cached shadow).

Targets (2 cores): closed loop >= 0.8x the bare render rate; true-state rollouts >= 1e7 state-steps/s.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from tools.bench.common import rate, report


def run(quick: bool = False) -> dict[str, Any]:
    import torch

    import airsim
    from airsim.loop import dynamics, rollout
    from airsim.taxinet import TrueStateController, VisionController, build

    rng = np.random.default_rng(0)
    n_air = 32 if quick else 64
    starts = np.column_stack(
        [rng.uniform(-8, 8, n_air), rng.uniform(100, 200, n_air), rng.uniform(-15, 15, n_air)]
    )
    rows: list[list[Any]] = []
    out: dict[str, Any] = {}
    for arch in ("tiny", "cnn"):
        torch.manual_seed(0)
        ctrl: Any = VisionController(build(arch))
        horizon = 2.0 if quick else 4.0
        with airsim.Sensor("KMWH") as sensor:  # a fresh shadow cache for every loop
            warm = starts[:4] + np.array([0.0, 0.0, 0.37])  # other headings than the run's
            rollout.run(ctrl, "KMWH", "morning-clear", warm, horizon=0.3, sensor=sensor)
            t = time.perf_counter()
            traj = rollout.run(ctrl, "KMWH", "morning-clear", starts, horizon=horizon, sensor=sensor)
            secs = time.perf_counter() - t
        steps = int(np.isfinite(traj.controls).sum())
        loop = steps / secs
        # the bare render rate over the same states the loop visited, on a fresh sensor: a heading
        # seen before reuses its cached shadow, so re-rendering them on a warm one would overstate it
        visited = traj.states[np.isfinite(traj.controls)]  # (steps, 3)
        with airsim.Sensor("KMWH") as cold:
            cold.render_batch(warm, "morning-clear")
            t = time.perf_counter()
            imgs = cold.render_batch(visited, "morning-clear")
            bare = len(visited) / (time.perf_counter() - t)
        inf = rate(lambda: len(ctrl.estimate(imgs[:256])), 1.0)  # noqa: B023
        rows.append([f"vision in the loop ({arch})", loop, bare, loop / bare, 1e3 / inf])
        out[f"loop_over_bare[{arch}]"] = loop / bare
        out[f"inference_ms_per_image[{arch}]"] = 1e3 / inf
    # true-state rollouts: batched integrator, no rendering
    n = 100_000 if quick else 1_000_000
    x = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(100, 250, n), rng.uniform(-30, 30, n)])
    pol = TrueStateController()

    def true_steps() -> int:
        s = x.copy()
        for _ in range(10):
            s = dynamics.step(s, pol(s, None))
        return 10 * n

    ts = rate(true_steps, 2.0)
    rows.append(["true-state (batched numpy step + P-control)", ts, float("nan"), float("nan"), float("nan")])
    out["true_state_steps_per_s"] = ts
    traj = rollout.run(pol, "KMWH", "morning-clear", x[:20000], horizon=10.0)
    t = time.perf_counter()
    traj = rollout.run(pol, "KMWH", "morning-clear", x[:20000], horizon=10.0)
    full = 20000 * len(traj.times) / (time.perf_counter() - t)
    rows.append(
        [
            "true-state via rollout.run (20k x 10 s, with bookkeeping)",
            full,
            float("nan"),
            float("nan"),
            float("nan"),
        ]
    )
    out["rollout_run_state_steps_per_s"] = full
    report(
        "controller",
        ["loop", "steps/s", "bare render img/s", "loop/bare", "inference ms/img"],
        rows,
        extra={"summary": out},
    )
    return out
