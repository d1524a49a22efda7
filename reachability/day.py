"""The day as a curve: a tube's failure share against the sun hour, the hour it crosses a threshold, and its truth.

For a tube that answers at any condition of its box (``Tube.value(states, Condition(...))``),
at each hour ``h`` of a sweep and cloud cover ``c``, over the initially safe cell centres ``x``
(``|px| < B``, py in the scored range)::

    failure share   F(h, c) = mean_x [V(x, (h, c)) <= 0]
    vision-caused   G(h, c) = mean_x [V(x, (h, c)) <= 0 and V_true(x) > 0]

with ``V_true`` the true-state loop's tube (the P-controller on the true state: what fails for
lack of control authority, at every hour alike). The crossing hour is the first hour at or
after ``scan_from`` where ``F`` reaches the threshold, linearly interpolated between sweep
hours. Truth points (``day_truth``) are vision-in-the-loop rollouts from uniform safe starts
at a few (hour, cloud) points: the failed and vision-caused shares with two-sided 95%
Clopper-Pearson intervals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from airsim.infra import defaults
from airsim.infra.errors import InputError
from reachability.sets import ReachableSet
from reachability.stats import clopper_pearson

DAY_CELLS = (60, 4, 60)  # (px, py, theta) safe-start cells of a sweep point: 14,400 states


def hour_name(hour: float, cloud: float) -> str:
    """The condition ``hour=H,cloud=C`` of a sweep point."""
    return f"hour={hour:g},cloud={cloud:g}"


@dataclass
class DayCurve:
    """Failure and vision-caused shares of the safe starts per cloud cover, over the sweep's hours."""

    hours: np.ndarray  # (H,) [h]
    failure: dict[float, np.ndarray]  # cloud -> (H,) F
    vision: dict[float, np.ndarray]  # cloud -> (H,) G
    seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "hours": [round(float(h), 4) for h in self.hours],
            "failure_share": {f"{c:g}": [round(float(v), 5) for v in a] for c, a in self.failure.items()},
            "vision_caused_share": {
                f"{c:g}": [round(float(v), 5) for v in a] for c, a in self.vision.items()
            },
            "seconds": round(self.seconds, 2),
        }


def day_curve(
    tube: ReachableSet,
    hours: Sequence[float] | np.ndarray,
    clouds: Sequence[float],
    true_state: ReachableSet | None = None,
    cells: Sequence[int] = DAY_CELLS,
) -> DayCurve:
    """``F`` and ``G`` (module docstring) of ``tube`` at every (hour, cloud); ``G = F`` without ``true_state``."""
    import time

    t0 = time.perf_counter()
    x = tube.cell_centres(cells, safe_start=True)  # (M, 3)
    true_fail = (
        true_state.contains(x, true_state.conditions[0]) if true_state is not None else np.zeros(len(x), bool)
    )
    fail, vis = {}, {}
    for c in clouds:
        inside = np.stack([tube.contains(x, hour_name(h, c)) for h in hours])  # (H, M)
        fail[float(c)] = inside.mean(axis=1)
        vis[float(c)] = (inside & ~true_fail).mean(axis=1)
    return DayCurve(np.asarray(hours, np.float64), fail, vis, time.perf_counter() - t0)


def crossing_hour(
    hours: Sequence[float] | np.ndarray,
    share: Sequence[float] | np.ndarray,
    threshold: float,
    scan_from: float | None = None,
) -> float | None:
    """The first hour at or after ``scan_from`` where ``share`` reaches ``threshold`` (linear between
    hours); the first sweep hour if it starts there; None if it never does."""
    h, s = np.asarray(hours, np.float64), np.asarray(share, np.float64)
    if h.shape != s.shape or len(h) < 1 or (np.diff(h) <= 0).any():
        raise InputError(f"`hours` must increase and match `share` in length; got {len(h)} and {len(s)}.")
    keep = h >= (h[0] if scan_from is None else scan_from)
    h, s = h[keep], s[keep]
    if not len(h):
        return None
    if s[0] >= threshold:
        return float(h[0])
    for i in range(1, len(h)):
        if s[i] >= threshold:
            w = (threshold - s[i - 1]) / (s[i] - s[i - 1])
            return float(h[i - 1] + w * (h[i] - h[i - 1]))
    return None


@dataclass
class TruthPoint:
    """Rollouts at one (hour, cloud): failed and vision-caused starts of the safe ones, with intervals."""

    hour: float
    cloud: float
    n_safe: int
    n_failed: int
    n_vision_caused: int
    tube_share: float  # the tube's F at this point (over the same rollouts' starts)
    failed_ci: tuple[float, float] = field(default=(0.0, 1.0))
    vision_ci: tuple[float, float] = field(default=(0.0, 1.0))

    def to_json(self) -> dict[str, Any]:
        n = max(self.n_safe, 1)
        return {
            "hour": self.hour,
            "cloud": self.cloud,
            "n_safe": self.n_safe,
            "failed": self.n_failed,
            "failed_share": round(self.n_failed / n, 4),
            "failed_ci95": [round(v, 4) for v in self.failed_ci],
            "vision_caused": self.n_vision_caused,
            "vision_caused_share": round(self.n_vision_caused / n, 4),
            "vision_caused_ci95": [round(v, 4) for v in self.vision_ci],
            "tube_share_of_these_starts": round(self.tube_share, 4),
        }


def day_truth(
    tube: ReachableSet,
    controller: str | Any,
    points: Sequence[tuple[float, float]],
    n: int,
    seed: int = 0,
    workers: int = defaults.WORKERS,
) -> tuple[list[TruthPoint], Any]:
    """Vision-in-the-loop rollouts (``reachability.verify``) at each (hour, cloud), with the true-state
    loop from the same starts; returns the truth points and the verification. ``controller`` is a saved
    controller's path (rolled out on ``workers``) or a loaded one (in this process)."""
    from reachability.verify import verify
    from reachability.vision_caused import true_state_failed, vision_caused

    names = [hour_name(h, c) for h, c in points]
    ver = verify(tube, controller, conditions=names, n=n, seed=seed, workers=workers)
    sets = vision_caused(ver, true_state_failed(ver, tube.domain.horizon_s), tube.domain.half_width_m)
    out = []
    for (h, c), name in zip(points, names, strict=True):
        s = sets[name]
        safe = np.abs(ver.states[name][:, 0]) < tube.domain.half_width_m
        n_failed = int((ver.failed[name] & safe).sum())
        in_tube = float((ver.values[name][safe] <= 0).mean()) if safe.any() else float("nan")
        out.append(
            TruthPoint(
                float(h),
                float(c),
                s.n_safe,
                n_failed,
                s.n_vision_caused,
                in_tube,
                clopper_pearson(n_failed, s.n_safe) if s.n_safe else (0.0, 1.0),
                s.ci,
            )
        )
    return out, ver


def true_state_tube(runway: str, grid: tuple[int, int, int] = (61, 5, 61)) -> ReachableSet:
    """The exact tube of the true-state loop (the P-controller on the true state; no rendering, any hour alike)."""
    from airsim.taxinet import TrueStateController
    from reachability.references.exact import flow_brt
    from reachability.samples import sample_state_policy

    return flow_brt(sample_state_policy(TrueStateController(), runway, ["morning-clear"], grid=grid))


def confirm_crossing(
    tube: ReachableSet,
    controller: str | Any,
    crossing: dict[float, float | None],
    n: int,
    offset_h: float = 0.5,
    seed: int = 1,
    workers: int = defaults.WORKERS,
    hours_range: tuple[float, float] = (0.0, 23.99),
) -> list[dict[str, Any]]:
    """Rollouts ``offset_h`` before and after each cloud's crossing hour (kept in ``hours_range``): is the
    failure share below the threshold before and above it after?"""
    lo, hi = hours_range
    points = [
        (round(min(max(h + s * offset_h, lo), hi), 3), c)
        for c, h in crossing.items()
        if h is not None
        for s in (-1, 1)
    ]
    if not points:
        return []
    truth, _ = day_truth(tube, controller, points, n, seed=seed, workers=workers)
    return [{**p.to_json(), "side": "before" if i % 2 == 0 else "after"} for i, p in enumerate(truth)]
