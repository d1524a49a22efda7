"""Many closed-loop jobs of several controllers on one process pool: the retraining's rollouts in one pass.

``airsim.loop.jobs.run_many`` starts a pool per call and sends a condition's few starts to
one worker. The retraining flies dozens of small batches (each tube's calibration, each
controller's shared starts, the true-state probe), so they go to one pool together, cut into
chunks of ``CHUNK`` aircraft that keep both workers busy; the outcome of a start does not
depend on the chunk it flies in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from airsim.infra import defaults

CHUNK = 8  # aircraft per work item: small, so a few dozen starts spread over the workers
_CACHE: dict[Any, Any] = {}  # per process: loaded policies and sensors


@dataclass(frozen=True)
class Flight:
    """``policy`` (a saved controller's path or a named policy) flown from ``starts`` (n, 3) for ``horizon_s``."""

    policy: str
    runway: str
    condition: str
    starts: np.ndarray
    horizon_s: float


@dataclass(frozen=True)
class Probe:
    """The true-state controller flown from ``starts`` (n, 3), every frame shown to each of ``networks``."""

    networks: tuple[str, ...]
    runway: str
    condition: str
    starts: np.ndarray
    horizon_s: float


Job = Flight | Probe


def _sensor(runway: str) -> Any:
    from airsim.camera.sensor import Sensor

    key = ("sensor", runway)
    if key not in _CACHE:
        _CACHE[key] = Sensor(runway)
    return _CACHE[key]


def _policy(name: str) -> Any:
    from airsim.loop.jobs import make_policy

    key = ("policy", name)
    if key not in _CACHE:
        _CACHE[key] = make_policy(name)
    return _CACHE[key]


def run_job(job: Job) -> Any:
    """One job in this process: a Flight's ``Trajectories``, or a Probe's ``(sums (M, 2), frames, failed)``."""
    from airsim.loop import rollout
    from safety.retrain_eval import probe_errors

    if isinstance(job, Probe):
        nets = [_policy(p) for p in job.networks]
        return probe_errors(nets, job.runway, job.condition, job.starts, job.horizon_s, _sensor(job.runway))
    policy = _policy(job.policy)
    sensor = _sensor(job.runway) if getattr(policy, "needs_images", True) else None
    return rollout.run(policy, job.runway, job.condition, job.starts, horizon=job.horizon_s, sensor=sensor)


def _item(item: tuple[int, Job]) -> Any:
    """A pool worker's unit: one torch thread per worker, so the workers do not fight over the cores."""
    if "threads" not in _CACHE:
        import torch

        torch.set_num_threads(1)
        _CACHE["threads"] = 1
    return run_job(item[1])


def _pieces(job: Job) -> list[Job]:
    """``job`` cut into chunks of at most CHUNK starts (a Probe too: its sums add up)."""
    from dataclasses import replace

    return [replace(job, starts=job.starts[s : s + CHUNK]) for s in range(0, len(job.starts), CHUNK)]


def _merge(job: Job, parts: list[Any]) -> Any:
    if isinstance(job, Probe):
        return (sum(p[0] for p in parts), sum(p[1] for p in parts), int(sum(p[2] for p in parts)))
    from airsim.loop.jobs import concat

    return concat(parts)


def fly(jobs: Sequence[Job], workers: int = defaults.WORKERS) -> list[Any]:
    """Every job's result, in ``jobs`` order, from one pool of ``workers`` processes (0: in this process)."""
    from airsim.infra.executors import make_executor

    items: list[tuple[int, Job]] = []
    owner: list[int] = []
    for j, job in enumerate(jobs):
        for piece in _pieces(job):
            items.append((len(items), piece))
            owner.append(j)
    results: dict[int, Any] = {}
    if items and workers:
        make_executor("local", workers=workers).run(_item, items, lambda it, r: results.__setitem__(it[0], r))
    for it in items if not workers else ():
        results[it[0]] = run_job(it[1])
    out = []
    for j, job in enumerate(jobs):
        out.append(_merge(job, [results[i] for i in range(len(items)) if owner[i] == j]))
    return out
