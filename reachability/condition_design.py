"""Conditions as a continuum: a box of sun hours and cloud covers, drawn on a seeded scrambled Sobol design.

A ``ConditionRange`` is the alternative to a list of presets: ``n`` points ``(sun_hour,
cloud_cover)`` inside ``[h0, h1] x [c0, c1]`` from a scrambled Sobol sequence
(``torch.quasirandom.SobolEngine``, seeded), so a few points cover the box evenly and the same
seed gives the same points. Each point is a condition ``hour=H,cloud=C`` (``airsim.condition``
parses it), so the policy samples drawn on the design carry their own ``(hour, cloud)`` in
their condition column, and the NRT trained on them normalises its condition input over the
box (``TrainConfig.condition_range``), not over the design's own extremes.

Text form: ``hour=17-21,cloud=0-1,n=12,seed=0`` (``cloud`` may be a single value; ``n`` and
``seed`` default to 12 and 0). A design may add ``focus_n`` points over a band of hours where the
failure set changes fast (``focus=17-20,focus_n=16``): a second Sobol design (seed + 1) over
``focus x clouds``, inside the same box, so the NRT still normalises over the whole day.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from airsim.world.conditions import ConditionError

DEFAULT_N = 12
_FORM = (
    "'hour=H0-H1,cloud=C0-C1,n=N,seed=S[,focus=F0-F1,focus_n=M]' with 0 <= H0 <= H1 < 24, "
    "0 <= C0 <= C1 <= 1, N >= 1, H0 <= F0 <= F1 <= H1, M >= 0"
)


@dataclass(frozen=True)
class ConditionRange:
    """A box of conditions and the seeded low-discrepancy design of ``n`` points drawn in it."""

    hours: tuple[float, float]  # sun hour range [h]
    clouds: tuple[float, float]  # cloud cover range [0, 1]
    n: int = DEFAULT_N  # design points (conditions)
    seed: int = 0  # scrambling seed of the Sobol sequence
    focus_hours: tuple[float, float] | None = None  # a band of hours with focus_n more points
    focus_n: int = 0  # points of the second design over focus_hours x clouds

    def __post_init__(self) -> None:
        (h0, h1), (c0, c1) = self.hours, self.clouds
        f0, f1 = self.focus_hours if self.focus_hours is not None else (h0, h1)
        ok = 0 <= h0 <= h1 < 24 and 0 <= c0 <= c1 <= 1 and self.n >= 1 and self.focus_n >= 0
        if not (ok and h0 <= f0 <= f1 <= h1) or (self.focus_n > 0 and self.focus_hours is None):
            raise ConditionError(f"condition range must be {_FORM}; got {self.text()!r}.")

    @property
    def size(self) -> int:
        """All design points: the box's ``n`` and the focus band's ``focus_n``."""
        return self.n + self.focus_n

    def text(self) -> str:
        """The range in its text form (``parse`` reads it back)."""
        (h0, h1), (c0, c1) = self.hours, self.clouds
        out = f"hour={h0:g}-{h1:g},cloud={c0:g}-{c1:g},n={self.n},seed={self.seed}"
        if self.focus_hours is not None and self.focus_n:
            out += f",focus={self.focus_hours[0]:g}-{self.focus_hours[1]:g},focus_n={self.focus_n}"
        return out

    @property
    def box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((h0, h1), (c0, c1)): the condition box the NRT normalises over."""
        return (tuple(self.hours), tuple(self.clouds))  # type: ignore[return-value]

    def points(self) -> np.ndarray:
        """The design (size, 2) (sun_hour, cloud_cover), rounded to 1e-3 so each point's name is exact:
        the box's ``n`` points, then the focus band's ``focus_n``."""
        pts = _sobol(self.hours, self.clouds, self.n, self.seed)
        if self.focus_hours is not None and self.focus_n:
            pts = np.concatenate([pts, _sobol(self.focus_hours, self.clouds, self.focus_n, self.seed + 1)])
        return pts

    def names(self) -> list[str]:
        """The design's conditions as ``hour=H,cloud=C`` names (distinct)."""
        names = list(dict.fromkeys(f"hour={h:g},cloud={c:g}" for h, c in self.points()))
        if len(names) < self.size:
            raise ConditionError(
                f"condition range {self.text()!r} must hold {self.size} distinct points at 1e-3; got {len(names)}."
            )
        return names

    def to_json(self) -> dict[str, Any]:
        """The range as JSON; the focus keys only where there is a focus band (older designs read the same)."""
        out = {k: v for k, v in asdict(self).items() if k not in ("focus_hours", "focus_n")}
        out.update(hours=list(self.hours), clouds=list(self.clouds))
        if self.focus_hours is not None and self.focus_n:
            out.update(focus_hours=list(self.focus_hours), focus_n=self.focus_n)
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ConditionRange:
        focus = d.get("focus_hours")
        return cls(
            tuple(d["hours"]),  # type: ignore[arg-type]
            tuple(d["clouds"]),  # type: ignore[arg-type]
            int(d["n"]),
            int(d["seed"]),
            tuple(focus) if focus is not None else None,  # type: ignore[arg-type]
            int(d.get("focus_n", 0)),
        )


def _sobol(hours: tuple[float, float], clouds: tuple[float, float], n: int, seed: int) -> np.ndarray:
    """``n`` scrambled Sobol points (n, 2) over ``hours x clouds``, rounded to 1e-3, hours below 24."""
    import torch

    engine = torch.quasirandom.SobolEngine(2, scramble=True, seed=seed)
    u = engine.draw(n).double().numpy()  # (n, 2) in [0, 1)
    lo = np.array([hours[0], clouds[0]])
    hi = np.array([hours[1], clouds[1]])
    pts = np.round(lo + u * (hi - lo), 3)
    pts[:, 0] = np.minimum(pts[:, 0], 23.999)
    return pts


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
        unknown = set(kv) - {"hour", "cloud", "n", "seed", "focus", "focus_n"}
        if unknown or "hour" not in kv:
            raise ValueError(f"unknown key {sorted(unknown)[0]!r}" if unknown else "no hour=")
        if ("focus" in kv) != ("focus_n" in kv):
            raise ValueError("focus= and focus_n= go together")
        return ConditionRange(
            _span(kv["hour"]),
            _span(kv.get("cloud", "0")),
            int(kv.get("n", DEFAULT_N)),
            int(kv.get("seed", 0)),
            _span(kv["focus"]) if "focus" in kv else None,
            int(kv.get("focus_n", 0)),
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
