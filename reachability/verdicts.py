"""The verdicts of a tube against closed-loop rollouts already run: counts, rates and exact bounds.

With ``A = {V <= 0}`` the tube and ``F`` the starts whose rollout left the runway, over the
initially safe starts ``|px| < B``::

    IoU               = |A & F| / |A | F|               (the tube against the failed starts)
    false-safe rate   = |F \\ A| / |not A|              (of the states the tube calls safe)
    false-unsafe rate = |A \\ F| / |A and |px| < B|      (of the initially safe states it calls unsafe)

each with its two-sided 95% Clopper-Pearson interval (the IoU's as the rate of ``A & F``
among the ``|A | F|`` states of the union) and, for the rates, a one-sided 95% upper bound
(``reachability.stats``). States already in the failure set ``|px| >= B`` lie in every tube
and fail at once, so they are left out. ``delta = max V over failed starts`` is the smallest
level whose super-level set ``{V > delta}`` held no failure on these rollouts (``delta <= 0``
when the tube was conservative; ``None`` when nothing failed).

The scoring costs no render: ``rescore(other, ver)`` scores another tube of the same runway on
the same rollouts, and a ``Verification`` saves and loads, so one set of truth rollouts scores
every tube. ``reachability.verify`` runs the rollouts.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.errors import InputError, MissingInput
from reachability.sets import ReachableSet
from reachability.stats import clopper_pearson, clopper_pearson_upper

CONFIDENCE = 0.95
FORMAT = "workbench.verification/1"


@dataclass(frozen=True)
class ConditionCheck:
    """Rollout verdicts of one condition (rates over the initially safe starts ``|px| < B``)."""

    condition: str
    n: int  # rollouts
    n_failed: int  # rollouts that left the runway within T
    n_tube_safe: int  # states with V > 0
    n_tube_unsafe_on_runway: int  # states with V <= 0 and |px| < B
    false_safe: int  # V > 0 but failed
    false_unsafe: int  # V <= 0, |px| < B, but did not fail
    false_safe_rate: float
    false_safe_upper: float  # one-sided CONFIDENCE Clopper-Pearson upper bound
    false_unsafe_rate: float
    false_unsafe_upper: float
    delta: float | None  # max V over failed starts: {V > delta} held no failure
    iou: float = float("nan")  # |A & F| / |A | F| over the initially safe starts (1 when both are empty)
    iou_interval: tuple[float, float] = (0.0, 1.0)  # two-sided CONFIDENCE Clopper-Pearson
    false_safe_interval: tuple[float, float] = (0.0, 1.0)
    false_unsafe_interval: tuple[float, float] = (0.0, 1.0)
    n_on_runway: int = 0  # starts with |px| < B
    n_failed_on_runway: int = 0  # of them, those that failed


@dataclass
class Verification:
    """Per-condition rollout checks of a tube, with the sampled states, values and outcomes."""

    checks: dict[str, ConditionCheck]
    states: dict[str, np.ndarray]  # (n, 3) per condition
    values: dict[str, np.ndarray]  # (n,) V [m]
    failed: dict[str, np.ndarray]  # (n,) bool
    confidence: float = CONFIDENCE
    seed: int = 0
    sampling: str = "safe-start"
    runway: str = ""
    meta: dict[str, Any] = field(default_factory=dict)  # policy, rollout seconds, workers

    def to_json(self) -> dict[str, Any]:
        return {
            "confidence": self.confidence,
            "bound": "one-sided Clopper-Pearson upper; intervals two-sided Clopper-Pearson",
            "seed": self.seed,
            "sampling": self.sampling,
            "runway": self.runway,
            "meta": self.meta,
            "conditions": {k: asdict(v) for k, v in self.checks.items()},
        }

    def save(self, directory: str | Path) -> Path:
        """The rollouts (states, outcomes) and their checks: ``rollouts.npz`` and ``verification.json``."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {}
        for i, c in enumerate(self.checks):
            arrays[f"states_{i}"] = self.states[c]
            arrays[f"failed_{i}"] = self.failed[c]
        tmp = out / "rollouts.tmp.npz"
        np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
        tmp.replace(out / "rollouts.npz")
        doc = {"format": FORMAT, "condition_order": list(self.checks), **self.to_json()}
        tmp_json = out / "verification.json.tmp"
        tmp_json.write_text(json.dumps(doc, indent=2, default=float))
        tmp_json.replace(out / "verification.json")
        return out

    @classmethod
    def load(cls, directory: str | Path, tube: ReachableSet) -> Verification:
        """Rollouts saved by ``save``, scored against ``tube`` (the values are recomputed from it)."""
        d = Path(directory)
        if not (d / "verification.json").exists() or not (d / "rollouts.npz").exists():
            raise MissingInput(f"`{d}` holds no saved rollouts (verification.json and rollouts.npz).")
        doc = json.loads((d / "verification.json").read_text())
        if doc.get("format") != FORMAT:
            raise InputError(f"`{d}/verification.json` must be {FORMAT}; got {doc.get('format')!r}.")
        with np.load(d / "rollouts.npz") as z:
            names = doc["condition_order"]
            states = {c: z[f"states_{i}"] for i, c in enumerate(names)}
            failed = {c: z[f"failed_{i}"].astype(bool) for i, c in enumerate(names)}
        return score(
            tube,
            states,
            failed,
            confidence=float(doc["confidence"]),
            seed=int(doc["seed"]),
            sampling=str(doc["sampling"]),
            meta=dict(doc.get("meta", {})),
        )

    def rollouts_per_second(self) -> float:
        """Vision-in-the-loop rollouts per wall-clock second of these runs (nan where not timed)."""
        s = float(self.meta.get("rollout_s", float("nan")))
        return sum(k.n for k in self.checks.values()) / s if s > 0 else float("nan")


def _rate(k: int, n: int, confidence: float) -> tuple[float, float, tuple[float, float]]:
    if n == 0:
        return float("nan"), 1.0, (0.0, 1.0)
    return k / n, clopper_pearson_upper(k, n, confidence), clopper_pearson(k, n, confidence)


def check(
    values: np.ndarray,
    failed: np.ndarray,
    on_runway: np.ndarray,
    condition: str,
    confidence: float = CONFIDENCE,
) -> ConditionCheck:
    """The verdict counts, rates and bounds of values (n,) [m] against rollout outcomes failed (n,), on_runway (n,)."""
    values, failed, on_runway = (np.asarray(a) for a in (values, failed, on_runway))
    safe = (values > 0.0) & on_runway  # (n,) called safe (a state off the runway never is)
    unsafe_rw = ~(values > 0.0) & on_runway  # (n,) in the tube, initially safe
    failed_rw = failed & on_runway
    fs, fu = int((safe & failed).sum()), int((unsafe_rw & ~failed).sum())
    fs_rate, fs_up, fs_ci = _rate(fs, int(safe.sum()), confidence)
    fu_rate, fu_up, fu_ci = _rate(fu, int(unsafe_rw.sum()), confidence)
    inter, union = int((unsafe_rw & failed_rw).sum()), int((unsafe_rw | failed_rw).sum())
    iou = inter / union if union else 1.0
    iou_ci = clopper_pearson(inter, union, confidence) if union else (0.0, 1.0)
    return ConditionCheck(
        condition=condition,
        n=len(values),
        n_failed=int(failed.sum()),
        n_tube_safe=int(safe.sum()),
        n_tube_unsafe_on_runway=int(unsafe_rw.sum()),
        false_safe=fs,
        false_unsafe=fu,
        false_safe_rate=fs_rate,
        false_safe_upper=fs_up,
        false_unsafe_rate=fu_rate,
        false_unsafe_upper=fu_up,
        delta=float(values[failed].max()) if failed.any() else None,
        iou=iou,
        iou_interval=iou_ci,
        false_safe_interval=fs_ci,
        false_unsafe_interval=fu_ci,
        n_on_runway=int(on_runway.sum()),
        n_failed_on_runway=int(failed_rw.sum()),
    )


def score(
    tube: ReachableSet,
    states: dict[str, np.ndarray],
    failed: dict[str, np.ndarray],
    *,
    confidence: float = CONFIDENCE,
    seed: int = 0,
    sampling: str = "safe-start",
    meta: dict[str, Any] | None = None,
) -> Verification:
    """``tube`` scored on rollouts already run: states (n, 3) and outcomes (n,) per condition."""
    for c in states:
        tube.check_condition(c)  # unknown conditions fail here, by name
    checks, values = {}, {}
    B = tube.domain.half_width_m
    for c, x in states.items():
        v = tube.value(x, c)  # (n,)
        checks[c] = check(v, failed[c], np.abs(x[:, 0]) < B, c, confidence)
        values[c] = v
    return Verification(
        checks=checks,
        states=dict(states),
        values=values,
        failed=dict(failed),
        confidence=confidence,
        seed=seed,
        sampling=sampling,
        runway=tube.domain.runway,
        meta=dict(meta or {}),
    )


def rescore(tube: ReachableSet, ver: Verification) -> Verification:
    """Another tube of the same runway scored on ``ver``'s rollouts: side by side at no render cost."""
    if ver.runway and tube.domain.runway != ver.runway:
        raise InputError(
            f"`tube` must be of runway {ver.runway!r}, the rollouts'; got {tube.domain.runway!r}."
        )
    return score(
        tube,
        ver.states,
        ver.failed,
        confidence=ver.confidence,
        seed=ver.seed,
        sampling=ver.sampling,
        meta=ver.meta,
    )
