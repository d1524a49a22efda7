"""Where verification rollouts start: the initially safe box, the whole cross-track box, or the tube's safe set.

``"safe-start"`` (the default) draws uniform over the initially safe part of the paper's
domain, ``|px| < B``, ``py`` in ``Domain.scored_py_range_m`` ([100, 250] m), ``theta`` in its
range: the truth a tube is judged by. ``"domain"`` draws over the whole cross-track box
``|px| <= X``, and ``"tube-safe"`` from the tube's safe set ``{V > 0}``; every sampling keeps
``py`` in the scored range (the tube's domain runs to 300 m only so that those starts'
rollouts stay inside it).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from airsim.infra.errors import InputError
from reachability.sets import ReachableSet

Sampling = Literal["safe-start", "domain", "tube-safe"]
SAMPLINGS = ("safe-start", "domain", "tube-safe")


def scored_box(tube: ReachableSet) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (3,) of the domain with ``py`` cut to the scored range: where rollouts start."""
    d = tube.domain
    lo, hi = d.lower.copy(), d.upper.copy()
    lo[1], hi[1] = d.scored_py_range_m
    return lo, hi


def _draw(
    tube: ReachableSet, condition: str, n: int, rng: np.random.Generator, tries: int = 100
) -> np.ndarray:
    """``n`` states (n, 3) uniform over the tube's safe set ``{V > 0}`` (rejection from the scored box)."""
    lo, hi = scored_box(tube)
    kept: list[np.ndarray] = []
    got = 0
    for _ in range(tries):
        x = rng.uniform(lo, hi, size=(max(4 * n, 1024), 3))
        kept.append(x[tube.value(x, condition) > 0.0])
        got += len(kept[-1])
        if got >= n:
            return np.concatenate(kept)[:n]
    raise InputError(
        f"`sampling='tube-safe'` needs safe states; the {condition!r} tube called {got} of "
        f"{tries * max(4 * n, 1024)} uniform states safe, short of n = {n}."
    )


def safe_starts(tube: ReachableSet, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` states (n, 3) uniform over the initially safe part of the scored box: |px| < B, py scored, theta."""
    d = tube.domain
    B = d.half_width_m
    lo = np.array([-B, d.scored_py_range_m[0], d.theta_range_deg[0]])
    hi = np.array([B, d.scored_py_range_m[1], d.theta_range_deg[1]])
    return rng.uniform(lo, hi, (n, 3))


def describe_starts(tube: ReachableSet, sampling: Sampling) -> str:
    """Where ``sampling`` draws the starts, in words with the numbers."""
    d = tube.domain
    (y0, y1), (t0, t1) = d.scored_py_range_m, d.theta_range_deg
    if sampling == "safe-start":
        return f"uniform over |px| < {d.half_width_m:g} m, py in [{y0:g}, {y1:g}] m, theta in [{t0:g}, {t1:g}] deg"
    if sampling == "domain":
        X = d.domain_half_width_m
        return f"uniform over |px| <= {X:g} m, py in [{y0:g}, {y1:g}] m, theta in [{t0:g}, {t1:g}] deg"
    return f"uniform over the tube's safe set {{V > 0}} with py in [{y0:g}, {y1:g}] m"


def starts(
    tube: ReachableSet, condition: str, n: int, rng: np.random.Generator, sampling: Sampling
) -> np.ndarray:
    """The ``n`` rollout starts (n, 3) of one condition under ``sampling``."""
    if sampling == "tube-safe":
        return _draw(tube, condition, n, rng)
    if sampling == "domain":
        return rng.uniform(*scored_box(tube), (n, 3))
    return safe_starts(tube, n, rng)
