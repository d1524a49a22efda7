"""Conditions as a continuum: a box of sun hours and cloud covers, drawn on a seeded scrambled Sobol design.

A ``ConditionRange`` is the alternative to a list of presets: ``n`` points ``(sun_hour,
cloud_cover)`` inside ``[h0, h1] x [c0, c1]`` from a scrambled Sobol sequence
(``torch.quasirandom.SobolEngine``, seeded), so a few points cover the box evenly and the same
seed gives the same points. Each point is a condition ``hour=H,cloud=C`` (``airsim.condition``
parses it), so the policy samples drawn on the design carry their own ``(hour, cloud)`` in
their condition column, and the NRT trained on them normalises its condition input over the
box (``TrainConfig.condition_range``), not over the design's own extremes.

Text form: ``hour=17-21,cloud=0-1,n=12,seed=0`` (``cloud`` may be a single value; ``n`` and
``seed`` default to 12 and 0).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from airsim.world.conditions import ConditionError

DEFAULT_N = 12
_FORM = "'hour=H0-H1,cloud=C0-C1,n=N,seed=S' with 0 <= H0 <= H1 < 24, 0 <= C0 <= C1 <= 1, N >= 1"


@dataclass(frozen=True)
class ConditionRange:
    """A box of conditions and the seeded low-discrepancy design of ``n`` points drawn in it."""

    hours: tuple[float, float]  # sun hour range [h]
    clouds: tuple[float, float]  # cloud cover range [0, 1]
    n: int = DEFAULT_N  # design points (conditions)
    seed: int = 0  # scrambling seed of the Sobol sequence

    def __post_init__(self) -> None:
        (h0, h1), (c0, c1) = self.hours, self.clouds
        if not (0 <= h0 <= h1 < 24 and 0 <= c0 <= c1 <= 1 and self.n >= 1):
            raise ConditionError(f"condition range must be {_FORM}; got {self.text()!r}.")

    def text(self) -> str:
        """The range in its text form (``parse`` reads it back)."""
        (h0, h1), (c0, c1) = self.hours, self.clouds
        return f"hour={h0:g}-{h1:g},cloud={c0:g}-{c1:g},n={self.n},seed={self.seed}"

    @property
    def box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((h0, h1), (c0, c1)): the condition box the NRT normalises over."""
        return (tuple(self.hours), tuple(self.clouds))  # type: ignore[return-value]

    def points(self) -> np.ndarray:
        """The design (n, 2) (sun_hour, cloud_cover), rounded to 1e-3 so each point's name is exact."""
        import torch

        engine = torch.quasirandom.SobolEngine(2, scramble=True, seed=self.seed)
        u = engine.draw(self.n).double().numpy()  # (n, 2) in [0, 1)
        lo = np.array([self.hours[0], self.clouds[0]])
        hi = np.array([self.hours[1], self.clouds[1]])
        pts = np.round(lo + u * (hi - lo), 3)
        pts[:, 0] = np.minimum(pts[:, 0], 23.999)
        return pts

    def names(self) -> list[str]:
        """The design's conditions as ``hour=H,cloud=C`` names (distinct)."""
        names = list(dict.fromkeys(f"hour={h:g},cloud={c:g}" for h, c in self.points()))
        if len(names) < self.n:
            raise ConditionError(
                f"condition range {self.text()!r} must hold {self.n} distinct points at 1e-3; got {len(names)}."
            )
        return names

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "hours": list(self.hours), "clouds": list(self.clouds)}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ConditionRange:
        return cls(tuple(d["hours"]), tuple(d["clouds"]), int(d["n"]), int(d["seed"]))  # type: ignore[arg-type]


def _span(text: str) -> tuple[float, float]:
    a, sep, b = text.partition("-")
    lo = float(a)
    return (lo, float(b) if sep else lo)


def parse_range(spec: str | dict[str, Any] | ConditionRange) -> ConditionRange:
    """A ``ConditionRange`` from its text form, a TOML table ``{hours=[..], clouds=[..], n=, seed=}`` or itself."""
    if isinstance(spec, ConditionRange):
        return spec
    if isinstance(spec, dict):
        try:
            return ConditionRange.from_json({"n": DEFAULT_N, "seed": 0, "clouds": [0.0, 0.0], **spec})
        except (KeyError, TypeError, ValueError) as err:
            raise ConditionError(f"condition range must be {_FORM}; got {spec!r} ({err}).") from None
    try:
        kv = dict(item.strip().split("=", 1) for item in spec.split(",") if item.strip())
        unknown = set(kv) - {"hour", "cloud", "n", "seed"}
        if unknown or "hour" not in kv:
            raise ValueError(f"unknown key {sorted(unknown)[0]!r}" if unknown else "no hour=")
        return ConditionRange(
            _span(kv["hour"]),
            _span(kv.get("cloud", "0")),
            int(kv.get("n", DEFAULT_N)),
            int(kv.get("seed", 0)),
        )
    except ConditionError:
        raise
    except ValueError as err:
        raise ConditionError(f"condition range must be {_FORM}; got {spec!r} ({err}).") from None


def condition_vector(condition: Any) -> np.ndarray:
    """The parameter vector (k,) float32 of a condition: a name or ``hour=H,cloud=C``, an ``airsim.Condition``
    or the vector itself (malformed text: a one-line ConditionError naming what is accepted)."""
    import airsim

    if isinstance(condition, str):
        return airsim.condition(condition).vector()
    if isinstance(condition, airsim.Condition):
        return condition.vector()
    return np.asarray(condition, np.float32).reshape(-1)


def inside(vec: np.ndarray, box: Any, tol: float = 1e-4) -> bool:
    """Whether the parameter vector (k,) lies in ``box`` ((lo, hi) per parameter)."""
    b = np.asarray(box, np.float64)
    return bool(vec.shape == (len(b),) and ((vec >= b[:, 0] - tol) & (vec <= b[:, 1] + tol)).all())
