"""The summary a study report opens with: each stage's headline beside the paper's figure, and where to look.

Read from the stages' metrics (so an older run's cached results summarise too); a stage that did
not run, or a metric it did not report, leaves its row out. The paper's figures come from
``safety.paper`` and ``docs/paper.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tools.report import StageResult

Row = tuple[str, str, str]  # finding, ours, paper


def _by_condition(m: dict[str, Any], prefix: str) -> dict[str, Any]:
    """``{condition: value}`` of the metrics named ``prefix[condition]``."""
    out = {}
    for k, v in m.items():
        if k.startswith(prefix + "[") and k.endswith("]") and k.count("[") == 1:
            out[k[len(prefix) + 1 : -1]] = v
    return out


def _controller(m: dict[str, Any]) -> list[Row]:
    if "val_cte_rmse_m" not in m:
        return []
    return [
        (
            "TaxiNet validation error, CTE [m] / HE [deg] (a constant predictor: "
            f"{m.get('constant_predictor_cte_m', '-')} / {m.get('constant_predictor_he_deg', '-')})",
            f"{m['val_cte_rmse_m']} / {m['val_he_rmse_deg']}",
            "-",
        )
    ]


def _rollouts(m: dict[str, Any]) -> list[Row]:
    rates = _by_condition(m, "vision_failure_rate")
    if not rates:
        return []
    ours = ", ".join(f"{c} {100 * v:.0f}%" for c, v in rates.items())
    if "true_state_failure_rate" in m:
        ours += f" (true state: {100 * m['true_state_failure_rate']:.0f}%)"
    return [("closed-loop failures with the camera in the loop, same starts", ours, "-")]


def _tube(m: dict[str, Any]) -> list[Row]:
    iou, fs = _by_condition(m, "truth_iou"), _by_condition(m, "truth_false_safe_upper95")
    if not iou:
        return []
    rows = [
        (
            "tube against vision-in-the-loop rollouts: IoU with the failed starts (worst to best)",
            f"{min(iou.values()):.3f} to {max(iou.values()):.3f}",
            "not reported (the paper scores against a grid solution)",
        )
    ]
    counts = _by_condition(m, "truth_false_safe")
    if fs:
        parts = [f"{c} {counts[c] + ' ' if c in counts else ''}(<= {100 * v:.1f}%)" for c, v in fs.items()]
        rows.append(
            (
                "starts the tube calls safe that failed, by condition (95% upper bound; wide where few are called safe)",
                ", ".join(parts),
                "-",
            )
        )
    return rows


def _detector(m: dict[str, Any]) -> list[Row]:
    from safety.paper import ALPHA, QHAT, TABLE_I_MEAN

    rows = []
    if "mean_recall_offline" in m:
        for i, (label, key) in enumerate(
            (("no CP", "nocp"), ("offline CP", "offline"), ("online CP", "online"))
        ):
            rec, acc = m.get(f"mean_recall_{key}"), m.get(f"mean_accuracy_{key}")
            if rec is None or acc is None:
                continue
            rows.append(
                (
                    f"detector at the held-out evening, Table I mean recall / accuracy, {label} (on-runway frames)",
                    f"{100 * rec:.1f} / {100 * acc:.1f}",
                    f"{TABLE_I_MEAN[2 * i]:.1f} / {TABLE_I_MEAN[2 * i + 1]:.1f}",
                )
            )
    if "auroc" in m:
        rows.append(("detector AUROC at the held-out evening", f"{m['auroc']:.3f}", "-"))
    if "qhat" in m:
        rows.append(
            ("conformal threshold: alpha, qhat", f"{m.get('alpha')}, {m['qhat']}", f"{ALPHA}, {QHAT}")
        )
    return rows


def _mitigation(m: dict[str, Any]) -> list[Row]:
    vbc = _by_condition(m, "vbc_tube_volume_pct")
    rows = []
    for key, name, paper in (
        ("speed_tube_volume_pct", "speed fallback, speed a 4th state", "14.83% vs 25.75% (-42%)"),
        ("pipeline_tube_volume_pct", "GPS fallback", "'significant' (figure only)"),
    ):
        pipe = _by_condition(m, key)
        common = [c for c in vbc if c in pipe]
        if common:
            a = sum(vbc[c] for c in common) / len(common)
            b = sum(pipe[c] for c in common) / len(common)
            change = 100 * (b - a) / a if a else float("nan")
            rows.append(
                (
                    f"tube of the safety pipeline ({name}) against the VBC's, % of the domain, mean of "
                    f"{len(common)} conditions",
                    f"{b:.1f}% vs {a:.1f}% ({change:+.0f}%)",
                    paper,
                )
            )
    if "rate_ratio" in m:
        rows.append(
            ("control rate of the pipeline / the VBC's", f"{m['rate_ratio']:.2f}x", "0.76x (25 / 33 Hz)")
        )
    return rows


def _retrain(m: dict[str, Any]) -> list[Row]:
    before, after = (
        _by_condition(m, "tube_safe_start_pct_before"),
        _by_condition(m, "tube_safe_start_pct_after"),
    )
    rows = []
    means, stds = _by_condition(m, "tube_change_pct_mean"), _by_condition(m, "tube_change_pct_std")
    if means:
        n = m.get("seeds", 1)
        parts = [f"{c} {v:+.0f}% ± {stds.get(c, 0.0):.0f}" for c, v in means.items()]
        rows.append(
            (
                f"tube change after retraining, % of safe starts, mean ± std over {n} seeds",
                "; ".join(parts),
                "-20% tube volume",
            )
        )
    elif before and after:
        parts = [f"{c} {before[c]:.1f}% -> {after[c]:.1f}%" for c in before if c in after]
        rows.append(("tube after one retraining, % of safe starts", "; ".join(parts), "-20% tube volume"))
    mean_katl = {k: v for k, v in m.items() if k.startswith("cte_error_change_pct_mean[KATL]")}
    katl = mean_katl or {k: v for k, v in m.items() if k.startswith("trajectory_cte_error_change_pct[KATL]")}
    if katl:
        ours = ", ".join(f"{k.rsplit('[', 1)[-1][:-1]} {v:+.0f}%" for k, v in katl.items())
        over = f", mean over {m.get('seeds')} seeds" if mean_katl else ""
        rows.append((f"prediction error along trajectories on the unseen KATL{over}", ours, "-10%"))
    return rows


HEADLINES: dict[str, Callable[[dict[str, Any]], list[Row]]] = {
    "controller": _controller,
    "rollouts": _rollouts,
    "tube": _tube,
    "detector": _detector,
    "mitigation": _mitigation,
    "retrain": _retrain,
}


def summary_markdown(results: dict[str, StageResult]) -> list[str]:
    """Markdown lines of the summary: one table of headlines (ours beside the paper's), then the figures."""
    rows: list[tuple[str, str, str, str]] = []
    for stage, fn in HEADLINES.items():
        if stage in results:
            rows += [(stage, *r) for r in fn(results[stage].metrics)]
    lines = ["## Summary", ""]
    if rows:
        lines += ["| stage | finding | ours | paper |", "|---|---|---|---|"]
        lines += [f"| [{s}](#{s}) | {f} | {o} | {p} |" for s, f, o, p in rows]
        lines.append("")
    figures = [(s, t, rel) for s, r in results.items() for t, rel in r.figures[:1]]
    if figures:
        lines += ["Figures, one per stage (all of them are in the stage sections below):", ""]
        lines += [f"- {s}: [{t}]({rel})" for s, t, rel in figures]
        lines.append("")
    return lines
