"""Verification of a tube by closed-loop rollouts: does a start the tube calls safe stay on the runway?

Per condition ``d``, ``n`` states are drawn and the real closed loop is run from each for ``T``
(``airsim.rollout.run``: a vision policy renders every control step). By default
(``sampling="safe-start"``) the starts are uniform over the initially safe part of the
paper's domain, ``|px| < B``, ``py`` in ``Domain.scored_py_range_m`` ([100, 250] m), ``theta`` in
its range: the truth a tube is judged by. ``"domain"`` draws over the whole cross-track box
``|px| <= X``, and ``"tube-safe"`` from the tube's safe set ``{V > 0}``; every sampling keeps
``py`` in the scored range (the tube's domain runs to 300 m only so that those starts' rollouts
stay inside it). With ``A = {V <= 0}`` the tube and ``F``
the states whose rollout left the runway, over the initially safe starts::

    IoU               = |A & F| / |A | F|               (the tube against the failed starts)
    false-safe rate   = |F \\ A| / |not A|              (of the states the tube calls safe)
    false-unsafe rate = |A \\ F| / |A and |px| < B|      (of the initially safe states it calls unsafe)

each with its two-sided 95% Clopper-Pearson interval (the IoU's as the rate of ``A & F``
among the ``|A | F|`` states of the union) and, for the rates, a one-sided 95% upper bound
(``reachability.stats``). States already in the failure set ``|px| >= B`` lie in every tube
and fail at once, so they are left out. ``delta = max V over failed starts`` is the smallest
level whose super-level set ``{V > delta}`` held no failure on these rollouts (``delta <= 0``
when the tube was conservative; ``None`` when nothing failed).

The rollouts cost renders, the scoring none: ``rescore(other, ver)`` scores another tube of
the same runway on the same rollouts (the exact and grid references, the residual-only NRT),
and a ``Verification`` saves and loads, so one set of truth rollouts scores every tube.

``calibrated_levels(ver)`` turns the deltas into levels, and ``tube.at_level(levels)`` into the
calibrated tube: the deepreach-verification step. Its false-safe rate is then measured on
fresh rollouts (another seed), not on the ones that chose the level, which would score it 0
by construction; ``calibrate_and_verify`` takes both counts before it runs (one look).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from airsim import rollout
from airsim.errors import InputError, MissingInput
from airsim.sensor import Sensor
from reachability.sets import ReachableSet
from reachability.stats import clopper_pearson, clopper_pearson_upper

CONFIDENCE = 0.95
Sampling = Literal["safe-start", "domain", "tube-safe"]
SAMPLINGS = ("safe-start", "domain", "tube-safe")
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
        tube.table.index(c)  # unknown conditions fail here, by name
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


def _roll(
    policy: str | Callable[..., Any],
    runway: str,
    condition: str,
    x: np.ndarray,
    horizon: float,
    sensor: Sensor | None,
    resolution: tuple[int, int] | None,
    workers: int,
    progress: bool,
) -> np.ndarray:
    """Whether each rollout from ``x`` left the runway (n,): in this process, or on ``workers`` for a named policy."""
    if isinstance(policy, str):
        from airsim.rollout_jobs import run_many

        traj = run_many(
            policy,
            runway,
            condition,
            x,
            horizon=horizon,
            workers=workers,
            resolution=resolution or (360, 200),
        )
        return traj.failed
    traj = rollout.run(
        policy, runway, condition, x, horizon=horizon, sensor=sensor, resolution=resolution, progress=progress
    )
    return traj.failed


def verify(
    tube: ReachableSet,
    policy: str | Callable[..., Any],
    runway: str | None = None,
    conditions: Sequence[str] | None = None,
    n: int = 1000,
    seed: int = 0,
    confidence: float = CONFIDENCE,
    sensor: Sensor | None = None,
    resolution: tuple[int, int] | None = None,
    progress: bool = False,
    sampling: Sampling = "safe-start",
    workers: int = 0,
) -> Verification:
    """Roll ``policy`` out from ``n`` starts per condition and score ``tube`` against the outcomes.

    ``policy`` is a policy object, or a name (``true``, ``gps``, a saved controller's path) that
    ``workers`` processes load and run in chunks (``airsim.rollout_jobs.run_many``; the same
    outcomes for any number of workers). ``runway`` defaults to the tube's (and must equal
    it); ``conditions`` to all of the tube's. ``sensor``/``resolution`` go to
    ``airsim.rollout.run`` for policies that need images. ``sampling`` picks the starts
    (module docstring): ``"safe-start"`` (default) is the truth over the initially safe box;
    ``"tube-safe"`` spends every rollout on the false-safe rate (false-unsafe and IoU are then
    not measured).
    """
    if sampling not in SAMPLINGS:
        raise InputError(f"`sampling` must be one of {', '.join(SAMPLINGS)}; got {sampling!r}.")
    d = tube.domain
    if runway is not None and runway != d.runway:
        raise InputError(f"`runway` must be the tube's runway {d.runway!r}; got {runway!r}.")
    if n < 1:
        raise InputError(f"`n` must be >= 1 rollouts per condition; got {n}.")
    if workers < 0:
        raise InputError(f"`workers` must be >= 0 (0: in this process); got {workers}.")
    names = list(conditions) if conditions is not None else list(tube.table.names)
    for c in names:
        tube.table.index(c)  # unknown conditions fail before any rollout
    rng = np.random.default_rng(seed)
    states, failed = {}, {}
    t0 = time.perf_counter()
    for c in names:
        x = starts(tube, c, n, rng, sampling)
        states[c] = x
        failed[c] = _roll(policy, d.runway, c, x, d.horizon_s, sensor, resolution, workers, progress)
    meta = {
        "policy": policy if isinstance(policy, str) else getattr(policy, "__name__", type(policy).__name__),
        "rollout_s": time.perf_counter() - t0,
        "workers": workers if isinstance(policy, str) else 0,
        "n_per_condition": n,
        "starts": describe_starts(tube, sampling),
    }
    return score(tube, states, failed, confidence=confidence, seed=seed, sampling=sampling, meta=meta)


def calibrated_levels(ver: Verification) -> dict[str, float]:
    """Per condition, the level [m] above which these rollouts held no failure: ``max(delta, 0)``.

    0 where nothing failed or every failure was already inside the tube. ``tube.at_level`` of
    them is the calibrated tube; verify it on rollouts of another seed.
    """
    return {c: max(k.delta, 0.0) if k.delta is not None else 0.0 for c, k in ver.checks.items()}


@dataclass
class Calibration:
    """A calibrated tube and how it was made: the rollouts that chose the levels, and the fresh ones that test it."""

    levels: dict[str, float]  # condition -> level [m]
    tube: ReachableSet  # {V <= level}
    chosen_by: Verification  # the tube-safe rollouts that chose the levels
    verified_by: Verification  # fresh tube-safe rollouts (another seed) of the calibrated tube


def calibrate_and_verify(
    tube: ReachableSet,
    policy: Any,
    conditions: Sequence[str],
    n_calibrate: int,
    n_verify: int,
    seed: int,
    *,
    progress: bool = False,
    workers: int = 0,
    sensor: Sensor | None = None,
) -> Calibration:
    """deepreach-verification's protocol, counts fixed before it runs: ``n_calibrate`` tube-safe rollouts per
    condition (seed ``seed``) choose each level, ``n_verify`` fresh ones (seed ``seed + 1``) test ``{V > level}``.

    ``sensor`` renders every rollout of an in-process policy (one is built per run when None)."""
    first = verify(
        tube,
        policy,
        conditions=conditions,
        n=n_calibrate,
        seed=seed,
        progress=progress,
        sampling="tube-safe",
        workers=workers,
        sensor=sensor,
    )
    levels = calibrated_levels(first)
    grown = tube.at_level(levels)
    fresh = verify(
        grown,
        policy,
        conditions=conditions,
        n=n_verify,
        seed=seed + 1,
        progress=progress,
        sampling="tube-safe",
        workers=workers,
        sensor=sensor,
    )
    return Calibration(levels, grown, first, fresh)
