"""Each stage's headline: the rows (finding, ours, the paper's) its metrics give the report's summary.

A stage's record names its headline (``Stage.headline``); the summary (``tools.summary``) reads it
from there. Read from the stages' metrics, so an older run's cached results summarise too; a metric
a stage did not report leaves its row out. The paper's figures come from ``safety.paper`` and
``docs/paper.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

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
    caused, ci = _by_condition(m, "vision_caused"), _by_condition(m, "vision_caused_ci95")
    if caused:
        rows.insert(
            0,
            (
                "failures the camera causes: the vision loop fails where the true-state loop holds, same starts "
                "(share of the safe starts, 95% CI)",
                ", ".join(f"{c} {v} {ci.get(c, '')}".rstrip() for c, v in caused.items()),
                "both by day (a side-stripe marking) and at night (Fig. 4)",
            ),
        )
    only, only_ci = _by_condition(m, "fails_only"), _by_condition(m, "fails_only_ci95")
    if only:
        rows.insert(
            1,
            (
                "starts that fail under one condition and not the other (vision loop, 95% CI)",
                ", ".join(f"{c}: {v} {only_ci.get(c, '')}".rstrip() for c, v in only.items()),
                "both directions exist (Fig. 4: morning-only and night-only starts)",
            ),
        )
    for cloud, hour in _by_condition(m, "day_crossing_hour").items():
        checks = m.get(f"day_checks[{cloud}]", "-")
        verdict = m.get(f"day_crossing_confirmed[{cloud}]", "-")
        rows.append(
            (
                f"from which hour it fails: the first hour after noon where the failure share of the safe starts "
                f"reaches the threshold, {cloud} ({m.get('day_tube', 'the tube')}); rollouts either side",
                f"{'never' if hour is None else f'{hour:g} h'}; {checks}: {verdict}",
                "not reported (the paper tests its presets)",
            )
        )
    if "day_truth_inside_ci" in m:
        rows.append(
            (
                "the day's curve against rollouts at hours away from the crossing: points where the tube's failure "
                "share lies inside the rollouts' 95% CI (same starts)",
                str(m["day_truth_inside_ci"]),
                "-",
            )
        )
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


def _teacher_and_student(m: dict[str, Any]) -> list[Row]:
    """The ImageNet teacher's and its distilled student's row (``student = true``), beside the default's figures."""
    if "auroc[student]" not in m:
        return []
    parts = [
        f"{key} {m[f'auroc[{key}]']:.3f} ({100 * m[f'mean_recall_offline[{key}]']:.1f} / "
        f"{100 * m[f'mean_accuracy_offline[{key}]']:.1f})"
        for key in ("teacher", "student")
        if f"mean_recall_offline[{key}]" in m
    ]
    return [
        (
            "the ImageNet EfficientNet-Lite0 teacher and its distilled compact student at the held-out evening: "
            "AUROC (offline CP mean recall / accuracy)",
            ", ".join(parts),
            "EfficientNet-B0: 99.2 / 89.8 (offline CP)",
        )
    ]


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
    rows += _teacher_and_student(m)
    if "qhat" in m:
        rows.append(
            ("conformal threshold: alpha, qhat", f"{m.get('alpha')}, {m['qhat']}", f"{ALPHA}, {QHAT}")
        )
    if "held_out_recall" in m:  # the guarantee, tested where it can fail: failures kept out of calibration
        rows.append(
            (
                "the guarantee in distribution: recall on held-out failures (never calibrated on) [95% CI]",
                f"{m['held_out_flagged']}/{m['held_out_n']}, {m['held_out_recall']:.3f} "
                f"[{m['held_out_recall_lo95']:.3f}, {m['held_out_recall_hi95']:.3f}]",
                f">= {1 - ALPHA:.3f} (target)",
            )
        )
    return rows


def _mean_over(m: dict[str, Any], keys: tuple[str, ...]) -> tuple[list[float], int] | None:
    """The mean of each ``key[condition]`` over the conditions every key has, and their count (None: none)."""
    by = [_by_condition(m, k) for k in keys]
    common = [c for c in by[0] if all(c in b for b in by)]
    if not common:
        return None
    return [sum(float(b[c]) for c in common) / len(common) for b in by], len(common)


def _mitigation(m: dict[str, Any]) -> list[Row]:
    """Each pipeline's tube against the VBC's, calibrated (the headline), the raw NRTs beside; the measured rate.

    A tube's figure is the calibrated one, chosen and checked by rollouts; a pipeline whose tube (or the
    VBC's) was not calibrated has no row."""
    rows = []
    for key, name, paper in (
        ("speed_tube", "speed fallback, speed a 4th state", "14.83% vs 25.75% (-42%)"),
        ("pipeline_tube", "GPS fallback", "'significant' (figure only)"),
    ):
        cal = _mean_over(m, ("vbc_tube_calibrated_safe_start_pct", f"{key}_calibrated_safe_start_pct"))
        if cal is None:
            continue
        (a, b), n = cal
        text = f"calibrated {b:.1f}% vs {a:.1f}% ({_pct_change(a, b)})"
        raw = _mean_over(m, ("vbc_tube_safe_start_pct", f"{key}_safe_start_pct"))
        if raw is not None:
            (ra, rb), _ = raw
            text += f"; raw NRTs {rb:.1f}% vs {ra:.1f}% ({_pct_change(ra, rb)})"
        rows.append(
            (
                f"tube of the safety pipeline ({name}) against the VBC's, % of the safe starts, mean of "
                f"{n} conditions (each tube at the level its rollouts chose and checked)",
                text,
                paper,
            )
        )
    if "rate_ratio" in m:
        rows.append(
            (
                "control rate of the pipeline / the VBC's, measured closed loop (render + decide, one aircraft; "
                "median of paired timings [quartiles])",
                f"{m['rate_ratio']:.2f}x"
                + (
                    f" [{m['rate_ratio_q25']:.2f}, {m['rate_ratio_q75']:.2f}]"
                    if "rate_ratio_q25" in m and "rate_ratio_q75" in m
                    else ""
                ),
                "0.76x (25 / 33 Hz)",
            )
        )
    return rows


def _pct_change(a: float, b: float) -> str:
    return f"{100 * (b - a) / a:+.0f}%" if a else "n/a"


def _retrain(m: dict[str, Any]) -> list[Row]:
    """The tube's change against the same seeds' baselines, and the prediction error on common frames."""
    rows = []
    means, stds = _by_condition(m, "tube_change_pct_mean"), _by_condition(m, "tube_change_pct_std")
    if means:
        n = m.get("seeds", 1)
        parts = [f"{c} {v:+.0f}% ± {stds.get(c, 0.0):.0f}" for c, v in means.items()]
        rows.append(
            (
                f"tube change after retraining (calibrated tubes: M rollouts choose each level, N fresh check it), "
                f"% of safe starts, mean ± std over {n} seeds, each against the original's tube of the same seed",
                "; ".join(parts),
                "-20% tube volume",
            )
        )
    prefix = "prediction_error_change_pct_mean[KATL]["
    katl = {k[len(prefix) : -1]: v for k, v in m.items() if k.startswith(prefix)}
    if katl:
        sd = "prediction_error_change_pct_std[KATL]["
        ours = ", ".join(f"{c} {v:+.0f}% ± {m.get(sd + c + ']', 0.0):.0f}" for c, v in katl.items())
        rows.append(
            (
                f"prediction error on the unseen KATL, the same frames for every network (true-state paths), "
                f"mean ± std over {m.get('seeds')} seeds",
                ours,
                "-10%",
            )
        )
    return rows


def _explain(m: dict[str, Any]) -> list[Row]:
    """Which scene element, removed, saves the vision-caused failures: per condition, the elements' shares."""
    explained = _by_condition(m, "explained_share")
    if not explained:
        return []
    parts = []
    for c, share in explained.items():
        prefix = f"explained_by[{c}]["
        by = {k[len(prefix) : -1]: v for k, v in m.items() if k.startswith(prefix)}
        named = ", ".join(f"{e} {100 * v:.0f}%" for e, v in sorted(by.items(), key=lambda kv: -kv[1]))
        n = m.get(f"explained_of[{c}]", "?")
        text = f"{c} (of {n}): {named or 'none'}; explained {100 * share:.0f}%"
        grouped = m.get(f"explained_with_groups_share[{c}]")
        if grouped is not None and grouped > share:
            gp = f"explained_by_group[{c}]["
            gs = ", ".join(k[len(gp) : -1] for k in m if k.startswith(gp))
            text += f", {100 * grouped:.0f}% with groups removed together ({gs})"
        parts.append(text)
    return [
        (
            "the scene element behind each vision-caused failure (the closed loop rerun with it removed stays on)",
            "; ".join(parts),
            "a side-stripe marking by day; the dark at night (qualitative)",
        )
    ]


@dataclass(frozen=True)
class Headline:
    """One stage's headline rows, and every metric they read with an example of its value.

    ``[c]`` in a metric's name stands for any condition (``truth_iou[night-clear]``). The list is
    what a reader of the headlines must cover (`workbench results`); its test builds a metrics
    dict from the examples: every headline must make rows from it, and each metric must change them.
    """

    rows: Callable[[dict[str, Any]], list[Row]]
    reads: dict[str, Any]


CONTROLLER = Headline(
    _controller,
    {
        "val_cte_rmse_m": 1.8,
        "val_he_rmse_deg": 2.9,
        "constant_predictor_cte_m": 4.1,
        "constant_predictor_he_deg": 5.2,
    },
)
ROLLOUTS = Headline(_rollouts, {"vision_failure_rate[c]": 0.25, "true_state_failure_rate": 0.05})
TUBE = Headline(
    _tube,
    {
        "truth_iou[c]": 0.93,
        "truth_false_safe_upper95[c]": 0.018,
        "truth_false_safe[c]": "7/796",
        "vision_caused[c]": "17/20",
        "vision_caused_ci95[c]": "[0.621, 0.968]",
        "fails_only[c]": "35/40",
        "fails_only_ci95[c]": "[0.732, 0.958]",
        "day_crossing_hour[c]": 17.5,
        "day_checks[c]": "before (17 h): 0/8 failed, CI [0.0, 0.369]",
        "day_crossing_confirmed[c]": "inconclusive",
        "day_tube": "a design of 16 conditions over the day",
        "day_truth_inside_ci": "3/4",
    },
)
EXPLAIN = Headline(
    _explain,
    {"explained_share[c]": 0.67, "explained_of[c]": "3", "explained_by[c][c]": 0.33},
)
DETECTOR = Headline(
    _detector,
    {
        **{
            f"mean_{what}_{key}": 0.9
            for what in ("recall", "accuracy")
            for key in ("nocp", "offline", "online")
        },
        "auroc": 0.96,
        "alpha": 0.005,
        "qhat": 0.9,
        "held_out_flagged": 369,
        "held_out_n": 371,
        "held_out_recall": 0.9946,
        "held_out_recall_lo95": 0.9807,
        "held_out_recall_hi95": 0.9993,
    },
)
MITIGATION = Headline(
    _mitigation,
    {
        f"{tube}_{kind}safe_start_pct[c]": 60.0 if tube == "vbc_tube" else 40.0
        for tube in ("vbc_tube", "speed_tube", "pipeline_tube")
        for kind in ("", "calibrated_")
    }
    | {"rate_ratio": 0.76},
)
RETRAIN = Headline(
    _retrain,
    {
        "seeds": 3,
        "tube_change_pct_mean[c]": -20.0,
        "tube_change_pct_std[c]": 6.0,
        "prediction_error_change_pct_mean[KATL][c]": -10.0,
        "prediction_error_change_pct_std[KATL][c]": 3.0,
    },
)
