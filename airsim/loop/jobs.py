"""Many closed-loop rollouts: named policies, chunks of aircraft on the dataset executors, merged.

A policy is named ``true`` (the true-state P-controller), ``gps`` (the noisy-state
controller, N(0, I) on px and theta, seeded) or a saved controller's path. Each worker keeps
one sensor and one loaded policy for the whole run; chunks are merged in start order, so
the result does not depend on the number of workers.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra import defaults
from airsim.infra.errors import InputError, MissingInput
from airsim.loop import budget as rollout_budget
from airsim.loop import rollout
from airsim.loop.rollout import Trajectories

CHUNK = 64  # aircraft per work item
POOL_MIN_CHUNKS = 2
"""Fewer chunks than this run in this process: one chunk runs on one worker anyway, and a spawned
pool costs ~5 s to start (imports, a sensor, the policy), more than a 64-aircraft chunk gains."""
_CACHE: dict[Any, Any] = {}


def make_policy(name: str, seed: int = 0) -> Any:
    """A named state policy (``airsim.taxinet.controller.NAMED_POLICIES``) or a saved controller's path."""
    from airsim.taxinet import load
    from airsim.taxinet.controller import NAMED_POLICIES, named_policy

    if name in NAMED_POLICIES:
        return named_policy(name, seed)
    if not (Path(name).exists() or Path(f"{name}.pt").exists() or Path(f"{name}.json").exists()):
        raise MissingInput(
            f"`controller` must be one of {', '.join(NAMED_POLICIES)} or a saved controller; "
            f"got {name!r} (no such file)."
        )
    return load(name)


def _chunk(item: tuple[int, str, str, str, np.ndarray, float, tuple[int, int], bool, int]) -> Trajectories:
    _, policy_name, runway, condition, states, horizon, resolution, frames, seed = item
    from airsim.camera.sensor import Sensor

    key = ("policy", policy_name, seed)
    if key not in _CACHE:
        _CACHE[key] = make_policy(policy_name, seed)
    policy = _CACHE[key]
    sensor = None
    if getattr(policy, "needs_images", True):
        skey = ("sensor", runway, resolution)
        if skey not in _CACHE:
            _CACHE[skey] = Sensor(runway, resolution=resolution)
        sensor = _CACHE[skey]
    return rollout.run(policy, runway, condition, states, horizon=horizon, sensor=sensor, keep_frames=frames)


def concat(parts: list[Trajectories]) -> Trajectories:
    """Trajectories of several runs of the same runway, condition and horizon, stacked over aircraft."""
    first = parts[0]
    out: dict[str, Any] = {}
    for f in fields(Trajectories):
        v = getattr(first, f.name)
        if f.name in ("states", "controls", "estimates", "alive", "failure_time", "failed", "speed_mps"):
            out[f.name] = np.concatenate([getattr(p, f.name) for p in parts])
        elif f.name in ("frames", "speeds", "flags"):  # optional arrays: present in every part or none
            out[f.name] = None if v is None else np.concatenate([getattr(p, f.name) for p in parts])
        else:
            out[f.name] = v
    return Trajectories(**out)


def run_many(
    policy: str,
    runway: str,
    condition: str,
    states: np.ndarray,
    *,
    horizon: float = 10.0,
    workers: int = 0,
    resolution: tuple[int, int] = defaults.RESOLUTION,
    keep_frames: bool = False,
    seed: int = 0,
    executor: str = "local",
    address: str | None = None,
) -> Trajectories:
    """Roll out ``policy`` from every state, in chunks of CHUNK aircraft on ``workers`` processes (or a Ray cluster)."""
    return run_conditions(
        policy,
        runway,
        {condition: states},
        horizon=horizon,
        workers=workers,
        resolution=resolution,
        keep_frames=keep_frames,
        seed=seed,
        executor=executor,
        address=address,
    )[condition]


def run_conditions(
    policy: str,
    runway: str,
    states: dict[str, np.ndarray],
    *,
    horizon: float = 10.0,
    workers: int = 0,
    resolution: tuple[int, int] = defaults.RESOLUTION,
    keep_frames: bool = False,
    seed: int = 0,
    executor: str = "local",
    address: str | None = None,
    progress: str | None = None,
) -> dict[str, Trajectories]:
    """``run_many`` for several conditions (condition -> its starts) on one pool, started once for all.

    Fewer than POOL_MIN_CHUNKS chunks in all run in this process (with the local executor);
    ``executor="ray"`` sends every chunk to the cluster at ``address`` (``airsim.infra.executors``).
    ``progress``: a label for a bar over the aircraft rolled out (None: no bar)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from airsim.infra.executors import make_executor

    xs = {c: np.asarray(x, np.float64) for c, x in states.items()}
    steps = rollout_budget.horizon_steps(horizon)  # at most MAX_HORIZON_S, before anything starts
    for x in xs.values():
        rollout_budget.check_record(len(x), steps, tuple(resolution) if keep_frames else None)  # type: ignore[arg-type]
    make_policy(policy, seed)  # fail fast on a bad name, in this process
    items: list[tuple[Any, ...]] = []
    owner: list[str] = []
    for c, x in xs.items():
        for s in range(0, len(x), CHUNK):
            owner.append(c)
            items.append(
                (
                    len(items),
                    policy,
                    runway,
                    c,
                    x[s : s + CHUNK],
                    horizon,
                    tuple(resolution),
                    keep_frames,
                    seed,
                )
            )
    results: dict[int, Trajectories] = {}
    if executor == "local" and len(items) < POOL_MIN_CHUNKS:
        workers = 0
    ex = make_executor(executor, workers=workers, address=address)
    ex.connect()
    columns = (TextColumn(f"[bold]{progress}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, disable=progress is None, transient=True) as bar:
        task = bar.add_task(progress or "", total=sum(len(x) for x in xs.values()))

        def done(item: tuple[Any, ...], tr: Trajectories) -> None:
            results[item[0]] = tr
            bar.update(task, advance=len(item[4]))

        ex.run(_chunk, items, done)
    out = {}
    for c in xs:
        traj = concat([results[i] for i in range(len(items)) if owner[i] == c])
        traj.meta.update({"policy": policy, "seed": seed, "resolution": list(resolution)})
        out[c] = traj
    return out


def parse_start(text: str) -> np.ndarray:
    """'px,py,theta' -> (1, 3)."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3:
        raise InputError(f"`--from` must be px,py,theta (m, m, deg); got {text!r}.")
    return np.array([vals])
