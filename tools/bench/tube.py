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
from dataclasses import dataclass
from typing import Any

import numpy as np

RUNWAY = "KMWH"
CONDITIONS = ("morning-clear", "night-overcast")
SAMPLE_GRID = (61, 9, 61)
EXHAUSTIVE = 1_000_000
COLUMNS = [
    "condition",
    "IoU vs grid",
    "false-safe vs grid",
    "NRT vol (|px|<B)",
    "grid vol (|px|<B)",
    "false-safe (rollouts)",
    "95% upper",
]


@dataclass(frozen=True)
class _Costs:
    """The measured seconds (and the sampling rate) of one run, in the units the summary reports."""

    sample_rate: float  # policy samples per second
    train_s: float
    grid_s: float
    verify_s: float
    state_traj_s: float  # per true-state trajectory
    vision_traj_s: float | None  # per vision trajectory; None without a GL backend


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
        airsim.loop.rollout.run(policy, RUNWAY, CONDITIONS[0], x[:1], horizon=0.3, sensor=sensor)  # warm-up
        t = time.perf_counter()
        traj = airsim.loop.rollout.run(policy, RUNWAY, CONDITIONS[0], x, horizon=10.0, sensor=sensor)
        elapsed = time.perf_counter() - t
    frames = int(np.isfinite(traj.controls).sum())  # rendered (aircraft, step) pairs; failures stop early
    return elapsed / max(frames, 1) * (len(traj.times) - 1)  # per full-length trajectory


def _state_seconds_per_trajectory(policy: Any, condition: str, n: int) -> float:
    """Wall time per true-state rollout from ``n`` initially safe starts (a third of the domain fails at t = 0)."""
    import airsim
    from tools.bench.common import rate

    rng = np.random.default_rng(1)
    B = airsim.runway(RUNWAY).half_width_m
    x = np.column_stack([rng.uniform(-B, B, n), rng.uniform(100, 250, n), rng.uniform(-30, 30, n)])
    return 1.0 / rate(lambda: len(airsim.loop.rollout.run(policy, RUNWAY, condition, x).failed))


def _vision_or_none(n: int) -> float | None:
    """``_vision_seconds_per_trajectory(n)``, or None (said on the console) where there is no GL backend."""
    try:
        return _vision_seconds_per_trajectory(n)
    except Exception as err:  # no GL backend here: report the state rollouts only
        from rich.console import Console

        Console().print(f"vision rollouts skipped: {err}")
        return None


def _condition_rows(
    tube: Any, grid: Any, checked: Any, conditions: list[str]
) -> tuple[list[list[Any]], dict[str, Any]]:
    """Per condition: the table row and the summary's record (the NRT against the grid and the rollouts)."""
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
    return rows, per_condition


def _summary(
    quick: bool, n_samples: int, cfg: Any, costs: _Costs, tube: Any, grid: Any, per_condition: dict[str, Any]
) -> dict[str, Any]:
    """The JSON summary of a run: the costs, the training config, the tube's residuals, per condition."""
    import torch

    import airsim

    vision_traj_s = costs.vision_traj_s
    return {
        "quick": quick,
        "samples": n_samples,
        "sample_rate_per_s": costs.sample_rate,
        "sample_s": n_samples / costs.sample_rate,
        "train_config": dataclasses.asdict(cfg),
        "train_s": costs.train_s,
        "train_step_s": costs.train_s / cfg.iterations,
        "residual_mean": tube.card["metrics"]["residual_mean"],
        "residual_p95": tube.card["metrics"]["residual_p95"],
        "grid_shape": list(grid.grid.shape),
        "grid_s": costs.grid_s,
        "verify_s": costs.verify_s,
        "state_rollout_s_per_trajectory": costs.state_traj_s,
        "state_rollouts_1e6_s": costs.state_traj_s * EXHAUSTIVE,
        "vision_rollout_s_per_trajectory": vision_traj_s,
        "vision_rollouts_1e6_h": None if vision_traj_s is None else vision_traj_s * EXHAUSTIVE / 3600,
        "torch_threads": torch.get_num_threads(),
        "conditions": per_condition,
        "dynamics": {
            "dt_s": airsim.loop.dynamics.CONTROL_PERIOD_S,
            "speed_mps": airsim.loop.dynamics.SPEED_MPS,
        },
    }


def _print_costs(n_samples: int, iterations: int, costs: _Costs) -> None:
    """One line of what each step cost, and what 10^6 rollouts alone would."""
    from rich.console import Console

    vision_traj_s, state_traj_s = costs.vision_traj_s, costs.state_traj_s
    vision = (
        "n/a"
        if vision_traj_s is None
        else f"{vision_traj_s:.3f} s/trajectory -> {vision_traj_s * EXHAUSTIVE / 3600:.0f} h for 10^6"
    )
    Console().print(
        f"sample {n_samples / costs.sample_rate:.3f} s, train {costs.train_s:.1f} s ({iterations} steps), "
        f"grid {costs.grid_s:.2f} s; rollouts: state {state_traj_s * 1e3:.2f} ms/trajectory "
        f"-> {state_traj_s * EXHAUSTIVE:.0f} s for 10^6; vision {vision}"
    )


def _measure(quick: bool) -> dict[str, Any]:
    """The protocol of the module docstring, step by step; prints the table and returns the summary."""
    import reachability
    from airsim.taxinet import TrueStateController
    from tools.bench.common import rate, report, timed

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
    tube, train_s = timed(lambda: reachability.train(samples, cfg, progress=False))
    grid, grid_s = timed(lambda: reachability.grid_brt(samples))
    n_verify = 500 if quick else 2000
    checked, verify_s = timed(
        lambda: reachability.verify(tube, policy, RUNWAY, conditions, n=n_verify, seed=0)
    )
    state_traj_s = _state_seconds_per_trajectory(policy, conditions[0], n_verify)
    costs = _Costs(sample_rate, train_s, grid_s, verify_s, state_traj_s, _vision_or_none(4 if quick else 16))
    rows, per_condition = _condition_rows(tube, grid, checked, conditions)
    summary = _summary(quick, n_samples, cfg, costs, tube, grid, per_condition)
    report("tube", COLUMNS, rows, extra={"summary": summary})
    _print_costs(n_samples, cfg.iterations, costs)
    return summary


def run(quick: bool = False) -> dict[str, Any]:
    """The benchmark (``quick``: a smoke-size run) on two torch threads; returns the JSON it writes."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(
        2
    )  # the two cores: a 3 x 256 sine MLP trains 1.7x faster on two threads than on one
    try:
        return _measure(quick)
    finally:
        torch.set_num_threads(threads)
