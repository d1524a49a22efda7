"""Vision-caused failures: starts from which the vision loop leaves the runway and the true-state loop does not.

A tube holds two kinds of failure. Starts too close to the edge, or heading at it too steeply,
fail for lack of control authority: the P-controller on the *true* state fails there too. The
others fail because the camera misled the network. Per condition, over the safe starts
``|px| < B`` of a verification (the vision loop's rollouts, ``reachability.verify``), the
true-state loop (``airsim.taxinet.TrueStateController``, no rendering) is rolled out from the
same starts, and::

    vision-caused = {x : vision loop fails from x} \\ {x : true-state loop fails from x}
    share         = |vision-caused| / |safe starts|     (two-sided 95% Clopper-Pearson)

``save_json`` writes ``{condition: {"starts", "n_safe", "n_vision_failed", "n_true_failed",
"n_vision_caused", "share", "ci"}}``, the file the attribution stage reads.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.errors import InputError, MissingInput
from airsim.loop import rollout
from airsim.taxinet.controller import TrueStateController
from reachability.stats import clopper_pearson
from reachability.verdicts import CONFIDENCE, Verification


@dataclass(frozen=True)
class VisionCaused:
    """One condition's vision-caused starts and the counts they come from (all over the safe starts)."""

    condition: str
    starts: np.ndarray  # (k, 3) (px [m], py [m], theta [deg]) where vision fails and the true state does not
    n_safe: int  # rollouts from |px| < B
    n_vision_failed: int  # of them, those the vision loop failed from
    n_true_failed: int  # ... and those the true-state loop failed from
    share: float  # n_vision_caused / n_safe (nan when n_safe = 0)
    ci: tuple[float, float]  # two-sided Clopper-Pearson interval of the share

    @property
    def n_vision_caused(self) -> int:
        return len(self.starts)

    def to_json(self) -> dict[str, Any]:
        return {
            "starts": [[round(float(v), 4) for v in x] for x in self.starts],
            "n_safe": self.n_safe,
            "n_vision_failed": self.n_vision_failed,
            "n_true_failed": self.n_true_failed,
            "n_vision_caused": self.n_vision_caused,
            "share": None if np.isnan(self.share) else self.share,
            "ci": [self.ci[0], self.ci[1]],
        }


def true_state_failed(ver: Verification, horizon_s: float) -> dict[str, np.ndarray]:
    """Whether the true-state loop leaves the runway within ``horizon_s`` from each of ``ver``'s starts (n,)."""
    if not ver.runway:
        raise InputError("`ver` must name its runway (a Verification made by `verify` or `score`); got ''.")
    policy = TrueStateController()
    return {c: rollout.run(policy, ver.runway, c, x, horizon=horizon_s).failed for c, x in ver.states.items()}


def classify(
    condition: str,
    states: np.ndarray,
    vision_failed: np.ndarray,
    true_failed: np.ndarray,
    half_width_m: float,
    confidence: float = CONFIDENCE,
) -> VisionCaused:
    """The vision-caused starts among ``states`` (n, 3), from both loops' outcomes (n,) and the edge ``B``."""
    x = np.asarray(states, np.float64)
    vis, true = np.asarray(vision_failed, bool), np.asarray(true_failed, bool)
    if not (len(x) == len(vis) == len(true)):
        raise InputError(
            f"`states`, `vision_failed` and `true_failed` must have one row per start; "
            f"got {len(x)}, {len(vis)}, {len(true)}."
        )
    safe = np.abs(x[:, 0]) < half_width_m  # (n,) initially on the runway
    caused = safe & vis & ~true
    n, k = int(safe.sum()), int(caused.sum())
    return VisionCaused(
        condition=condition,
        starts=x[caused],
        n_safe=n,
        n_vision_failed=int((safe & vis).sum()),
        n_true_failed=int((safe & true).sum()),
        share=k / n if n else float("nan"),
        ci=clopper_pearson(k, n, confidence) if n else (0.0, 1.0),
    )


def vision_caused(
    ver: Verification, true_failed: dict[str, np.ndarray], half_width_m: float
) -> dict[str, VisionCaused]:
    """Per condition of ``ver`` (vision-loop rollouts), its vision-caused starts given the true-state outcomes."""
    missing = [c for c in ver.states if c not in true_failed]
    if missing:
        raise InputError(
            f"`true_failed` must hold every condition of `ver`; got none for {', '.join(missing)}."
        )
    return {
        c: classify(c, ver.states[c], ver.failed[c], true_failed[c], half_width_m, ver.confidence)
        for c in ver.states
    }


def save_json(sets: dict[str, VisionCaused], path: str | Path) -> Path:
    """``{condition: VisionCaused.to_json()}`` at ``path``, written whole (a reader never sees half a file)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps({c: s.to_json() for c, s in sets.items()}, indent=2))
    tmp.replace(out)
    return out


def load_json(path: str | Path) -> dict[str, VisionCaused]:
    """The sets ``save_json`` wrote."""
    p = Path(path)
    if not p.exists():
        raise MissingInput(f"`{p}` does not exist: the tube stage writes it (tube/vision_caused.json).")
    doc = json.loads(p.read_text())
    return {
        c: VisionCaused(
            condition=c,
            starts=np.asarray(d["starts"], np.float64).reshape(-1, 3),
            n_safe=int(d["n_safe"]),
            n_vision_failed=int(d["n_vision_failed"]),
            n_true_failed=int(d["n_true_failed"]),
            share=float("nan") if d["share"] is None else float(d["share"]),
            ci=(float(d["ci"][0]), float(d["ci"][1])),
        )
        for c, d in doc.items()
    }
