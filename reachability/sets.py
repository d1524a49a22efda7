"""Queries shared by every reachable tube: value, membership, slices, volumes and agreement.

A tube answers ``V(x, d)`` [m] at the horizon ``T`` for states ``x`` in its domain and the
conditions ``d`` of its table; the tube (the states that leave the runway within ``T``) is::

    NRT(d) = {x : V(x, d) <= 0}

Volumes and comparisons are midpoint sums over a regular grid of cells: the fraction of cell
centres inside the tube. They count the paper's starts ``py in [100, 250]``
(``Domain.scored_py_range_m``; the domain reaches 50 m further, where those starts go), and
comparisons only initially safe states ``|px| < B``: the failure set itself lies in every
tube and would inflate agreement.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

import airsim
from airsim.infra.errors import InputError
from reachability.domain import SLICE_PY_M, ConditionTable, Domain

Condition = str | airsim.Condition | Sequence[float] | np.ndarray  # a name, a point d, or its parameters
VOLUME_CELLS = (120, 6, 120)  # (px, py, theta) cells of the midpoint sums (0.25 m x 25 m x 0.5 deg on KMWH)


def midpoints(lo: float, hi: float, n: int) -> np.ndarray:
    """Centres (n,) of n equal cells over [lo, hi]."""
    if n < 1:
        raise InputError(f"`n` must be >= 1 cells; got {n}.")
    return lo + (np.arange(n) + 0.5) * (hi - lo) / n


class ReachableSet(ABC):
    """A tube over ``domain`` for the conditions of ``table``: subclasses give ``V`` at the horizon."""

    domain: Domain
    table: ConditionTable

    @abstractmethod
    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        """V (N,) [m] at states (N, 3) float64 inside the domain, for condition row ``row``."""

    @property
    def conditions(self) -> list[str]:
        return list(self.table.names)

    def value(self, states: Any, condition: Condition) -> np.ndarray:
        """``V(x, d)`` (N,) [m] at ``T`` of states (N, 3) (px m, py m, theta deg); <= 0 inside the tube."""
        row = self.table.index(condition)
        x = self.domain.check(states)
        return self._values(x, row)

    def check_condition(self, condition: Condition) -> None:
        """Raise a one-line InputError unless the tube answers for ``condition`` (here: a row of its table)."""
        self.table.index(condition)

    def contains(self, states: Any, condition: Condition) -> np.ndarray:
        """Whether states (N, 3) lie in the tube, ``V <= 0`` (bool (N,)): they leave the runway within T."""
        return self.value(states, condition) <= 0.0

    def slice(
        self, condition: Condition, py: float = SLICE_PY_M, n_px: int = 121, n_theta: int = 121
    ) -> tuple[np.ndarray, tuple[float, float, float, float]]:
        """``V`` over the (px, theta) plane at down-track ``py`` [m].

        Returns ``values (n_theta, n_px)`` with ``values[i, j] = V(px_j, py, theta_i)`` on
        ``px_j = linspace(-X, X, n_px)``, ``theta_i = linspace(th_min, th_max, n_theta)``, and
        ``extent = (px_min, px_max, th_min, th_max)``.
        """
        if n_px < 2 or n_theta < 2:
            raise InputError(f"`n_px` and `n_theta` must be >= 2; got {n_px}, {n_theta}.")
        X = self.domain.domain_half_width_m
        t0, t1 = self.domain.theta_range_deg
        px, th = np.linspace(-X, X, n_px), np.linspace(t0, t1, n_theta)
        T, P = np.meshgrid(th, px, indexing="ij")  # (n_theta, n_px)
        states = np.stack([P.ravel(), np.full(P.size, float(py)), T.ravel()], axis=1)
        return self.value(states, condition).reshape(n_theta, n_px), (-X, X, t0, t1)

    def cell_centres(self, cells: Sequence[int] = VOLUME_CELLS, safe_start: bool = False) -> np.ndarray:
        """Centres (M, 3) of the (px, py, theta) cells of the scored box (py in ``scored_py_range_m``),
        or of its part ``|px| < B``."""
        nx, ny, nt = (int(n) for n in cells)
        half = self.domain.half_width_m if safe_start else self.domain.domain_half_width_m
        axes = (
            midpoints(-half, half, nx),
            midpoints(*self.domain.scored_py_range_m, ny),
            midpoints(*self.domain.theta_range_deg, nt),
        )
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)

    def cell_values(
        self, condition: Condition, n: Sequence[int] = VOLUME_CELLS, safe_start: bool = False
    ) -> np.ndarray:
        """``V`` (M,) at ``cell_centres(n, safe_start)``, computed once per tube, condition and cells: the volumes
        and comparisons of a report read the same tube many times (an NRT's 86,400 cells cost ~0.2 s)."""
        cache: dict[tuple[str, tuple[int, ...], bool], np.ndarray] = self.__dict__.setdefault(
            "_cell_cache", {}
        )
        key = (repr(condition), tuple(int(k) for k in n), bool(safe_start))
        if key not in cache:
            cache[key] = self._cell_values(condition, n, safe_start)
            cache[key].flags.writeable = False
        return cache[key]

    def _cell_values(self, condition: Condition, n: Sequence[int], safe_start: bool) -> np.ndarray:
        return self.value(self.cell_centres(n, safe_start), condition)

    def volume(self, condition: Condition, n: Sequence[int] = VOLUME_CELLS) -> float:
        """Fraction of the scored box in the tube: ``mean over cell centres of [V <= 0]`` on ``n`` cells."""
        return float((self.cell_values(condition, n) <= 0.0).mean())

    def volume_safe_start(self, condition: Condition, n: Sequence[int] = VOLUME_CELLS) -> float:
        """Fraction of the initially safe starts ``|px| < B`` (py in the scored range) that leave the runway within T."""
        return float((self.cell_values(condition, n, safe_start=True) <= 0.0).mean())

    def at_level(self, levels: Mapping[str, float] | float) -> LevelSet:
        """This tube grown to ``{V <= level(d)}``, e.g. at a level calibrated by rollouts (``reachability.calibrated_levels``).

        ``levels`` is one level [m] for every condition or a level per condition name (the
        missing ones stay at 0). A level > 0 calls fewer states safe; the result is a tube like
        any other (value, contains, volume, compare, verify).
        """
        return LevelSet(self, levels)

    def compare(
        self, other: ReachableSet, condition: Condition, n: Sequence[int] = VOLUME_CELLS
    ) -> dict[str, float]:
        """Agreement with a reference tube ``other`` over initially safe cell centres ``|px| < B``.

        ``iou = |A & R| / |A | R|`` (A = this tube, R = the reference; 1 when both are empty),
        ``false_safe = |R \\ A| / M`` (this tube calls safe what the reference does not) and
        ``false_unsafe = |A \\ R| / M``, as fractions of the M compared states.
        """
        a = self.cell_values(condition, n, safe_start=True) <= 0.0
        r = other.cell_values(condition, n, safe_start=True) <= 0.0
        union = int((a | r).sum())
        return {
            "iou": float((a & r).sum() / union) if union else 1.0,
            "false_safe": float((r & ~a).mean()),
            "false_unsafe": float((a & ~r).mean()),
            "volume": float(a.mean()),
            "volume_reference": float(r.mean()),
            "n": len(a),
        }


class LevelSet(ReachableSet):
    """A tube at other levels: ``V'(x, d) = V(x, d) - level(d)``, so its safe set is ``{V > level(d)}``."""

    def __init__(self, base: ReachableSet, levels: Mapping[str, float] | float) -> None:
        self.base, self.domain, self.table = base, base.domain, base.table
        names = list(base.table.names)
        if isinstance(levels, Mapping):
            unknown = sorted(set(levels) - set(names))
            if unknown:
                raise InputError(
                    f"`levels` names unknown condition {unknown[0]!r}; the tube has {', '.join(names)}."
                )
            by_name = {c: float(levels.get(c, 0.0)) for c in names}
        else:
            by_name = dict.fromkeys(names, float(levels))
        bad = {c: v for c, v in by_name.items() if not np.isfinite(v)}
        if bad:
            raise InputError(f"`levels` must be finite metres; got {bad}.")
        self.levels = by_name
        self._row_levels = np.array([by_name[c] for c in names])

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        return self.base._values(states, row) - self._row_levels[row]

    def _cell_values(self, condition: Condition, n: Sequence[int], safe_start: bool) -> np.ndarray:
        """The base's cell values (computed once for every level) less this level."""
        level = self._row_levels[self.table.index(condition)]
        return self.base.cell_values(condition, n, safe_start) - level


def inside_one_outside_other(
    s: ReachableSet, inside: Condition, outside: Condition, py: float = SLICE_PY_M
) -> np.ndarray | None:
    """A state at ``py`` in the tube of ``inside`` but not of ``outside``, nearest the centre; None if none."""
    v_in, ext = s.slice(inside, py=py)
    v_out, _ = s.slice(outside, py=py)
    mask = (v_in <= 0) & (v_out > 0)
    if not mask.any():
        return None
    th, px = np.nonzero(mask)
    pxs = np.linspace(ext[0], ext[1], v_in.shape[1])[px]
    ths = np.linspace(ext[2], ext[3], v_in.shape[0])[th]
    B = s.domain.half_width_m
    score = np.abs(pxs) / B + np.abs(ths) / 30.0
    k = int(np.argmin(np.where(np.abs(pxs) < B, score, np.inf)))
    return np.array([pxs[k], py, ths[k]])


def starts_between(
    inner: ReachableSet, outer: ReachableSet, condition: Condition, n: int, seed: int, py: float = SLICE_PY_M
) -> np.ndarray:
    """Up to ``n`` safe starts (|px| < B) at ``py`` inside ``outer``'s tube and outside ``inner``'s (N, 3).

    E.g. the starts a mitigation saves: in the VBC's tube, outside the pipeline's. Drawn from
    4,000 uniform candidates over ``(px, theta)``, seeded.
    """
    d = outer.domain
    rng = np.random.default_rng(seed)
    B = d.half_width_m
    t0, t1 = d.theta_range_deg
    x = np.column_stack([rng.uniform(-B, B, 4000), np.full(4000, py), rng.uniform(t0, t1, 4000)])
    keep = outer.contains(x, condition) & ~inner.contains(x, condition)
    return x[keep][:n]
