"""The analysis domain of a tube and its condition table: what every tube, grid and sample set shares.

The domain is the box ``px in [-X, X]``, ``py in [py_min, py_max]``, ``theta in [th_min, th_max]``
[m, m, deg] on a runway with failure set ``|px| >= B``, analysed over a horizon ``T`` [s]. Volumes,
IoUs and false-safe rates count the starts of the paper, ``py in [100, 250]`` (``scored_py_range_m``). The
condition table names the environment conditions ``d`` a tube was computed for, each with its
parameter vector ``(sun_hour, cloud_cover)`` (``airsim.condition(name).vector()``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import airsim
from airsim.infra.errors import InputError
from airsim.world.conditions import PARAMETERS, ConditionError

HORIZON_S = 10.0  # T of the paper
SLICE_PY_M = 110.0  # down-track position [m] of the paper's (px, theta) slices, and of ours
PY_RANGE_M = (100.0, 300.0)  # down-track range: starts in [100, 250] travel <= v T = 50 m in T
SCORED_PY_RANGE_M = (100.0, 250.0)  # the paper's starts: volumes, IoU and false-safe rates count these
THETA_RANGE_DEG = (-30.0, 30.0)
_MATCH_TOL = 1e-4  # a parameter vector names a table row when it is this close to it


@dataclass(frozen=True)
class Domain:
    """The state box a tube answers for, on one runway, over one horizon."""

    runway: str
    half_width_m: float  # B: failure set |px| >= B, l(x) = B - |px|
    domain_half_width_m: float  # X: px in [-X, X]
    py_range_m: tuple[float, float]
    theta_range_deg: tuple[float, float]
    horizon_s: float = HORIZON_S

    def __post_init__(self) -> None:
        B, X = self.half_width_m, self.domain_half_width_m
        if not 0 < B <= X:
            raise InputError(f"`half_width_m` must be in (0, domain_half_width_m={X}]; got {B}.")
        for name in ("py_range_m", "theta_range_deg"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise InputError(f"`{name}` must be (min, max) with min < max; got ({lo}, {hi}).")
        if not self.horizon_s > 0:
            raise InputError(f"`horizon_s` must be > 0; got {self.horizon_s}.")

    @classmethod
    def of_runway(
        cls,
        runway: str,
        py_range_m: Sequence[float] = PY_RANGE_M,
        theta_range_deg: Sequence[float] = THETA_RANGE_DEG,
        horizon_s: float = HORIZON_S,
    ) -> Domain:
        """The domain of a registered runway: its ``B`` and ``X``, and the given py, theta ranges."""
        spec = airsim.runway(runway)
        return cls(
            runway=spec.name,
            half_width_m=float(spec.half_width_m),
            domain_half_width_m=float(spec.domain_half_width_m),
            py_range_m=(float(py_range_m[0]), float(py_range_m[1])),
            theta_range_deg=(float(theta_range_deg[0]), float(theta_range_deg[1])),
            horizon_s=float(horizon_s),
        )

    @property
    def lower(self) -> np.ndarray:
        """Lower corner (3,) of the box [m, m, deg]."""
        return np.array([-self.domain_half_width_m, self.py_range_m[0], self.theta_range_deg[0]])

    @property
    def upper(self) -> np.ndarray:
        """Upper corner (3,) of the box [m, m, deg]."""
        return np.array([self.domain_half_width_m, self.py_range_m[1], self.theta_range_deg[1]])

    @property
    def scored_py_range_m(self) -> tuple[float, float]:
        """The down-track range volumes and comparisons count: the paper's starts ``SCORED_PY_RANGE_M``
        within the domain (the domain's own range where the two do not overlap, e.g. a test's small box).

        The domain reaches 50 m further (``PY_RANGE_M``) because a start at 250 m travels there in T.
        """
        lo = max(self.py_range_m[0], SCORED_PY_RANGE_M[0])
        hi = min(self.py_range_m[1], SCORED_PY_RANGE_M[1])
        return (lo, hi) if lo < hi else self.py_range_m

    def describe(self) -> str:
        X, (y0, y1), (t0, t1) = self.domain_half_width_m, self.py_range_m, self.theta_range_deg
        return f"px in [-{X:g}, {X:g}], py in [{y0:g}, {y1:g}], theta in [{t0:g}, {t1:g}]"

    def check(self, states: Any, what: str = "states", tol: float = 1e-6) -> np.ndarray:
        """``states`` as an (N, 3) float64 array inside the box, or a one-line ValueError naming the first offender."""
        x = np.asarray(states, np.float64)
        if x.ndim == 1:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != 3:
            raise InputError(
                f"`{what}` must be (px, py, theta_deg) rows of shape (N, 3); got shape {x.shape}."
            )
        if not np.isfinite(x).all():
            row = int(np.argwhere(~np.isfinite(x).all(axis=1))[0, 0])
            raise InputError(f"`{what}` must be finite; row {row} is {x[row].tolist()}.")
        lo, hi = self.lower - tol, self.upper + tol
        bad = (x < lo) | (x > hi)  # (N, 3)
        if bad.any():
            row, col = (int(i) for i in np.argwhere(bad)[0])
            name = ("px", "py", "theta")[col]
            raise InputError(
                f"`{what}` must lie in the domain ({self.describe()}); "
                f"row {row} has {name} = {x[row, col]:g}."
            )
        return x

    def to_json(self) -> dict[str, Any]:
        return {
            "runway": self.runway,
            "half_width_m": self.half_width_m,
            "domain_half_width_m": self.domain_half_width_m,
            "py_range_m": list(self.py_range_m),
            "theta_range_deg": list(self.theta_range_deg),
            "horizon_s": self.horizon_s,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Domain:
        return cls(
            runway=str(d["runway"]),
            half_width_m=float(d["half_width_m"]),
            domain_half_width_m=float(d["domain_half_width_m"]),
            py_range_m=(float(d["py_range_m"][0]), float(d["py_range_m"][1])),
            theta_range_deg=(float(d["theta_range_deg"][0]), float(d["theta_range_deg"][1])),
            horizon_s=float(d["horizon_s"]),
        )


@dataclass(frozen=True)
class ConditionTable:
    """Condition names and their parameter vectors ``params[i] = airsim.condition(names[i]).vector()``."""

    names: tuple[str, ...]
    params: np.ndarray  # (C, k) float32

    def __post_init__(self) -> None:
        p = np.asarray(self.params, np.float32)
        if p.ndim != 2 or p.shape[0] != len(self.names) or p.shape[0] == 0:
            raise InputError(
                f"`params` must be (C, k) with one row per condition name ({len(self.names)}); "
                f"got shape {p.shape}."
            )
        if len(set(self.names)) != len(self.names):
            raise InputError(f"`names` must be distinct; got {list(self.names)}.")
        object.__setattr__(self, "params", p)

    @classmethod
    def of(cls, conditions: Sequence[str]) -> ConditionTable:
        """The table of condition names (presets or ``hour=H,cloud=C``); unknown names list the valid ones."""
        if isinstance(conditions, str):
            conditions = [conditions]
        if not len(conditions):
            raise InputError("`conditions` must name at least one condition; got none.")
        rows = [airsim.condition(c).vector() for c in conditions]  # ConditionError on an unknown name
        return cls(names=tuple(str(c) for c in conditions), params=np.stack(rows).astype(np.float32))

    def __len__(self) -> int:
        return len(self.names)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return (
            PARAMETERS
            if self.params.shape[1] == len(PARAMETERS)
            else tuple(f"p{i}" for i in range(self.params.shape[1]))
        )

    def index(self, condition: str | airsim.Condition | Sequence[float] | np.ndarray) -> int:
        """Row of a condition given by name, by ``hour=H,cloud=C``, as an ``airsim.Condition`` or by
        its parameter vector (k,)."""
        valid = ", ".join(self.names)
        if isinstance(condition, airsim.Condition):
            condition = condition.vector()
        if isinstance(condition, str):
            if condition in self.names:
                return self.names.index(condition)
            try:
                vec = airsim.condition(condition).vector()
            except ConditionError:
                vec = None
            if vec is not None:
                hit = self._match(vec)
                if hit is not None:
                    return hit
            raise InputError(
                f"`condition` must be one of this tube's conditions ({valid}); got {condition!r}."
            )
        vec = np.asarray(condition, np.float64).reshape(-1)
        if vec.shape != (self.params.shape[1],):
            raise InputError(
                f"`condition` must be a name or a parameter vector of length {self.params.shape[1]}; "
                f"got shape {vec.shape}."
            )
        hit = self._match(vec)
        if hit is None:
            raise InputError(
                f"`condition` must be one of this tube's conditions ({valid}); got parameters {vec.tolist()}."
            )
        return hit

    def _match(self, vec: np.ndarray) -> int | None:
        d = np.abs(self.params.astype(np.float64) - vec[None]).max(axis=1)  # (C,)
        i = int(np.argmin(d))
        return i if d[i] <= _MATCH_TOL else None

    def to_json(self) -> dict[str, Any]:
        return {
            "names": list(self.names),
            "parameters": list(self.parameter_names),
            "params": self.params.tolist(),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ConditionTable:
        return cls(names=tuple(d["names"]), params=np.asarray(d["params"], np.float32))
