"""The truth-by-rollouts table: several tubes scored side by side on the same vision-in-the-loop rollouts.

One row per (condition, tube): the share of the rollout starts the tube holds, its IoU with the
starts that failed, and its false-safe and false-unsafe rates, each with the two-sided 95%
Clopper-Pearson interval of ``reachability.verify``. The ``tube verify`` command, the ``tube``
stage and the ``tube_vision`` benchmark print it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from reachability.verify import ConditionCheck, Verification

HEADERS = [
    "condition",
    "tube",
    "failed starts",
    "tube holds % of starts",
    "IoU with failed",
    "IoU 95% CI",
    "false-safe",
    "false-safe rate",
    "95% CI",
    "false-unsafe",
    "false-unsafe rate",
    "95% CI",
]


def interval(ci: tuple[float, float], digits: int = 3) -> str:
    """``[lo, hi]`` of an interval, rounded."""
    return f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def row(condition: str, name: str, k: ConditionCheck) -> list[Any]:
    """One table row of a tube's check on one condition's rollouts."""
    n_safe, n_unsafe = k.n_tube_safe, k.n_tube_unsafe_on_runway
    return [
        condition,
        name,
        f"{k.n_failed_on_runway}/{k.n_on_runway}",
        round(100 * n_unsafe / k.n_on_runway, 1) if k.n_on_runway else None,
        round(k.iou, 3),
        interval(k.iou_interval),
        f"{k.false_safe}/{n_safe}",
        round(k.false_safe_rate, 4) if n_safe else None,
        interval(k.false_safe_interval, 4),
        f"{k.false_unsafe}/{n_unsafe}",
        round(k.false_unsafe_rate, 4) if n_unsafe else None,
        interval(k.false_unsafe_interval, 4),
    ]


COMPACT_HEADERS = [
    "condition",
    "tube",
    "failed",
    "IoU [95% CI]",
    "false-safe [95% CI]",
    "false-unsafe [95% CI]",
]


def compact_row(condition: str, name: str, k: ConditionCheck) -> list[str]:
    """The row in six columns, for a terminal: counts, rates and intervals together."""
    fs = "-" if not k.n_tube_safe else f"{k.false_safe}/{k.n_tube_safe} {interval(k.false_safe_interval, 4)}"
    n_u = k.n_tube_unsafe_on_runway
    fu = "-" if not n_u else f"{k.false_unsafe}/{n_u} {interval(k.false_unsafe_interval, 4)}"
    return [
        condition,
        name,
        f"{k.n_failed_on_runway}/{k.n_on_runway}",
        f"{k.iou:.3f} {interval(k.iou_interval)}",
        fs,
        fu,
    ]


def truth_rows(scored: Mapping[str, Verification], conditions: Sequence[str]) -> list[list[Any]]:
    """Rows of every tube in ``scored`` (name -> its check on the shared rollouts), condition by condition."""
    return [row(c, name, ver.checks[c]) for c in conditions for name, ver in scored.items()]


def title(ver: Verification) -> str:
    """The table's caption: what the rollouts were and what the intervals are."""
    n = ver.meta.get("n_per_condition", "?")
    return (
        f"truth by rollouts: {n} vision-in-the-loop rollouts per condition, starts "
        f"{ver.meta.get('starts', ver.sampling)} (seed {ver.seed}); every tube "
        "scored on the same rollouts; IoU of the tube with the starts that failed, false-safe of the "
        "starts it calls safe, false-unsafe of those it calls unsafe; two-sided 95% Clopper-Pearson"
    )
