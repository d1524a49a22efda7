"""Reachability benchmark: what a tube costs and how good it is, against the exhaustive alternative.

For the true-state P-controller on KMWH over two conditions: time to sample the policy, time to
train the NRT at the CPU default (``reachability.TrainConfig()``), time to solve the grid
reference, the NRT's IoU and false-safe fraction against the grid (initially safe states), its
false-safe rate against rollouts (with the one-sided 95% Clopper–Pearson bound), and the cost
of answering by rollouts alone: seconds per trajectory (true state, and vision with rendering
every control step) extrapolated to 10^6 trajectories.

Torch runs on one thread: on the shared 2-core development machine two threads were several
times slower under contention. ``quick`` trains 200 steps instead of the default's 1000.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

RUNWAY = "KMWH"
CONDITIONS = ("morning-clear", "night-overcast")
SAMPLE_GRID = (61, 9, 61)
EXHAUSTIVE = 1_000_000


def _vision_seconds_per_trajectory(n: int) -> float:
    """Wall time per 10 s vision rollout (a fresh TinyTaxiNet: rendering dominates, not the weights)."""
    import torch

    import airsim
    from airsim.taxinet import VisionController, build

    torch.manual_seed(0)
    policy: Any = VisionController(build("tiny"))  # rollout.Policy's alias types images as optional
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(100, 250, n), rng.uniform(-5, 5, n)])
    with airsim.Sensor(RUNWAY) as sensor:
        airsim.rollout.run(policy, RUNWAY, CONDITIONS[0], x[:1], horizon=0.3, sensor=sensor)  # warm-up
        t = time.perf_counter()
        traj = airsim.rollout.run(policy, RUNWAY, CONDITIONS[0], x, horizon=10.0, sensor=sensor)
        elapsed = time.perf_counter() - t
    frames = int(np.isfinite(traj.controls).sum())  # rendered (aircraft, step) pairs; failures stop early
    return elapsed / max(frames, 1) * (len(traj.times) - 1)  # per full-length trajectory


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run) as one protocol read top-down, each step used once
    (long on purpose: the module docstring lists the steps); returns the JSON it writes."""
    import torch

    import airsim
    import reachability
    from airsim.taxinet import TrueStateController
    from tools.bench.common import rate, report

    threads = torch.get_num_threads()
    torch.set_num_threads(
        2
    )  # the two cores: a 3 x 256 sine MLP trains 1.7x faster on two threads than on one
    try:
        policy = TrueStateController()
        conditions = list(CONDITIONS)
        n_samples = len(conditions) * int(np.prod(SAMPLE_GRID))
        sample_rate = rate(
            lambda: len(reachability.sample_state_policy(policy, RUNWAY, conditions, grid=SAMPLE_GRID)),
            min_seconds=0.5,
        )
        samples = reachability.sample_state_policy(policy, RUNWAY, conditions, grid=SAMPLE_GRID)

        cfg = reachability.TrainConfig()
        if quick:
            cfg = dataclasses.replace(cfg, iterations=200)
        t = time.perf_counter()
        tube = reachability.train(samples, cfg, progress=False)
        train_s = time.perf_counter() - t

        t = time.perf_counter()
        grid = reachability.grid_brt(samples)
        grid_s = time.perf_counter() - t

        n_verify = 500 if quick else 2000
        t = time.perf_counter()
        checked = reachability.verify(tube, policy, RUNWAY, conditions, n=n_verify, seed=0)
        verify_s = time.perf_counter() - t
        # rollouts alone, from initially safe states (a third of the domain fails at t = 0)
        rng = np.random.default_rng(1)
        B = airsim.runway(RUNWAY).half_width_m
        x = np.column_stack(
            [rng.uniform(-B, B, n_verify), rng.uniform(100, 250, n_verify), rng.uniform(-30, 30, n_verify)]
        )
        state_traj_s = 1.0 / rate(lambda: len(airsim.rollout.run(policy, RUNWAY, conditions[0], x).failed))
        try:
            vision_traj_s: float | None = _vision_seconds_per_trajectory(4 if quick else 16)
        except Exception as err:  # no GL backend here: report the state rollouts only
            from rich.console import Console

            Console().print(f"vision rollouts skipped: {err}")
            vision_traj_s = None

        rows: list[list[Any]] = []
        per_condition: dict[str, Any] = {}
        for c in conditions:
            cmp = tube.compare(grid, c)
            chk = checked.checks[c]
            per_condition[c] = {
                "iou_vs_grid": cmp["iou"],
                "false_safe_vs_grid": cmp["false_safe"],
                "false_unsafe_vs_grid": cmp["false_unsafe"],
                "volume_safe_start": cmp["volume"],
                "volume_safe_start_grid": cmp["volume_reference"],
                "rollouts": chk.n,
                "false_safe_rate": chk.false_safe_rate,
                "false_safe_upper95": chk.false_safe_upper,
                "false_unsafe_rate": chk.false_unsafe_rate,
                "delta_m": chk.delta,
            }
            rows.append(
                [
                    c,
                    cmp["iou"],
                    cmp["false_safe"],
                    cmp["volume"],
                    cmp["volume_reference"],
                    chk.false_safe_rate,
                    chk.false_safe_upper,
                ]
            )
        summary: dict[str, Any] = {
            "quick": quick,
            "samples": n_samples,
            "sample_rate_per_s": sample_rate,
            "sample_s": n_samples / sample_rate,
            "train_config": dataclasses.asdict(cfg),
            "train_s": train_s,
            "train_step_s": train_s / cfg.iterations,
            "residual_mean": tube.card["metrics"]["residual_mean"],
            "residual_p95": tube.card["metrics"]["residual_p95"],
            "grid_shape": list(grid.grid.shape),
            "grid_s": grid_s,
            "verify_s": verify_s,
            "state_rollout_s_per_trajectory": state_traj_s,
            "state_rollouts_1e6_s": state_traj_s * EXHAUSTIVE,
            "vision_rollout_s_per_trajectory": vision_traj_s,
            "vision_rollouts_1e6_h": None if vision_traj_s is None else vision_traj_s * EXHAUSTIVE / 3600,
            "torch_threads": torch.get_num_threads(),
            "conditions": per_condition,
            "dynamics": {"dt_s": airsim.dynamics.CONTROL_PERIOD_S, "speed_mps": airsim.dynamics.SPEED_MPS},
        }
        report(
            "reach",
            [
                "condition",
                "IoU vs grid",
                "false-safe vs grid",
                "NRT vol (|px|<B)",
                "grid vol (|px|<B)",
                "false-safe (rollouts)",
                "95% upper",
            ],
            rows,
            extra={"summary": summary},
        )
        from rich.console import Console

        vision = (
            "n/a"
            if vision_traj_s is None
            else f"{vision_traj_s:.3f} s/trajectory -> {vision_traj_s * EXHAUSTIVE / 3600:.0f} h for 10^6"
        )
        Console().print(
            f"sample {n_samples / sample_rate:.3f} s, train {train_s:.1f} s ({cfg.iterations} steps), "
            f"grid {grid_s:.2f} s; rollouts: state {state_traj_s * 1e3:.2f} ms/trajectory "
            f"-> {state_traj_s * EXHAUSTIVE:.0f} s for 10^6; vision {vision}"
        )
        return summary
    finally:
        torch.set_num_threads(threads)
