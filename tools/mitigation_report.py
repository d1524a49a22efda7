"""The report of the pipeline's evaluation (``safety.mitigation.evaluate_pipeline``): its metrics, tables and figures.

Shared by the mitigation stage, `workbench mitigation eval` and the mitigation benchmark; volumes
are shown in % of the domain or of the safe starts, rounded here and nowhere else.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from reachability.domain import SLICE_PY_M
from safety.mitigation import POLICIES, PipelineEvaluation
from tools.mitigation_tables import calibrated_table, gps_tube_table, speed_table, union_table
from tools.report import StageResult

VBC, GPS, SPEED = POLICIES


def mitigation_report(ev: PipelineEvaluation) -> StageResult:
    """Metrics, tables and figures (paths under ``ev.out``) of the pipeline's evaluation, in the stage's order."""
    res = StageResult()
    res.metrics.update(
        pipeline_tube_train_seconds=round(ev.gps_train_seconds, 1),
        samples_flagged=ev.samples_flagged,
        samples=ev.samples,
        threshold=round(ev.threshold, 4),
    )
    gps_tube_table(res, ev.gps)
    union_table(res, ev.union, ev.union_draws)
    speed_table(res, ev.speed)
    calibrated_table(res, ev.conditions)
    _slices_figure(res, ev)
    _failures_table(res, ev)
    _paths_figures(res, ev)
    _control_rate_table(res, ev)
    paper_table(res, ev.conditions)
    return res


def tube_stage_levels(metrics: dict[str, Any]) -> dict[str, float] | None:
    """The VBC tube's calibrated levels [m] per condition from the tube stage's metrics (None: it calibrated none)."""
    levels = {k[len("level_m[") : -1]: float(v) for k, v in metrics.items() if k.startswith("level_m[")}
    return levels or None


def _slices_figure(res: StageResult, ev: PipelineEvaluation) -> None:
    """Slices of the tubes at py = SLICE_PY_M: the VBC's, the GPS pipeline's, the speed pipeline's (Fig. 10e-f)."""
    from tools.figures import slices_png

    t = ev.tubes
    tubes = {
        "VBC": t["vbc"],
        "pipeline (GPS fallback)": t["gps"],
        "pipeline (speed fallback, 5 m/s)": t["speed"],
    }
    fig = slices_png(tubes, ev.conditions, ev.out / "pipeline_slices.png")
    res.figures.append(
        (
            f"slices at py = {SLICE_PY_M:g} m: the VBC's tube, the GPS pipeline's, the speed pipeline's at its "
            "start speed (paper Fig. 10e-f)",
            str(fig),
        )
    )


def _failures_table(res: StageResult, ev: PipelineEvaluation) -> None:
    """Closed-loop failures of every policy from the same starts, per condition, into ``res``."""
    f = ev.failures
    rows = []
    for c in ev.conditions:
        row: list[Any] = [c, len(f.starts)]
        for name in POLICIES:
            row.append(f.failures[name][c])
            res.metrics[f"failures[{name}][{c}]"] = f.failures[name][c]
        if c in f.flagged_share.get(SPEED, {}):
            row.append(round(f.flagged_share[SPEED][c], 3))
        rows.append(row)
    res.tables.append(
        (
            "closed-loop failures from the same uniform starts (vision in the loop)",
            [
                "condition",
                "starts",
                "VBC",
                "pipeline (GPS)",
                "pipeline (speed)",
                "frames flagged (speed run)",
            ],
            rows,
        )
    )


def _paths_figures(res: StageResult, ev: PipelineEvaluation) -> None:
    """Top views of the saved paths (the speed pipeline's coloured by speed), or a note that no start was saved."""
    from tools.figures.trajectories import top_view_png

    p = ev.paths
    for name, traj in p.trajectories.items():
        color = "speed" if name == "pipeline_speed" else "outcome"
        fig = top_view_png(traj, ev.out / f"paths_{name}.png", color_by=color)
        res.figures.append(
            (
                f"{p.condition}: {name.replace('_', ' ')} from starts in the VBC tube only (Fig. 10g-h)",
                str(fig),
            )
        )
    if not p.trajectories:
        res.notes.append(
            f"No start at py = {SLICE_PY_M:g} m lies in the VBC tube and outside the pipeline tube at {p.condition}."
        )


def _control_rate_table(res: StageResult, ev: PipelineEvaluation) -> None:
    """The control rate [steps/s] of the VBC and of the pipeline, timed side by side, into ``res``."""
    r = ev.rate
    vbc, pipe, ratio = round(r["vbc_hz"], 1), round(r["pipeline_hz"], 1), round(r["ratio"], 3)
    q25, q75 = round(r.get("ratio_q25", r["ratio"]), 3), round(r.get("ratio_q75", r["ratio"]), 3)
    res.metrics.update(vbc_hz=vbc, pipeline_hz=pipe, rate_ratio=ratio, rate_ratio_q25=q25, rate_ratio_q75=q75)
    res.tables.append(
        (
            "control rate, one aircraft, render + decide per step, one torch thread (paper: 33 Hz VBC, 25 Hz pipeline); "
            f"the ratio is the median of {r.get('repeats', 1)} paired timings, with their quartiles",
            ["", "VBC", "pipeline", "ratio", "ratio 25%", "ratio 75%"],
            [["steps/s", vbc, pipe, ratio, q25, q75]],
        )
    )


def paper_table(res: StageResult, conds: list[str]) -> None:
    """The paper's mitigation figures beside ours (tube volumes over every condition here, calibrated where the
    evaluation calibrated them with the raw NRT's beside; control rates, measured), from ``res``'s metrics."""
    m = res.metrics

    def mean(key: str) -> float | None:
        if any(f"{key}[{c}]" not in m for c in conds):
            return None
        return round(float(np.mean([float(m[f"{key}[{c}]"]) for c in conds])), 2)

    def pair(pipe: str) -> str:
        vbc, p = mean("vbc_tube_safe_start_pct"), mean(f"{pipe}_safe_start_pct")
        text = f"raw NRTs {vbc}% -> {p}% ({_change(vbc, p)})"
        vc, pc = mean("vbc_tube_calibrated_safe_start_pct"), mean(f"{pipe}_calibrated_safe_start_pct")
        if vc is not None and pc is not None:
            return f"calibrated {vc}% -> {pc}% ({_change(vc, pc)}); {text}"
        return f"not calibrated; {text}"

    rows = [
        ["tube volume, VBC -> speed pipeline", "25.75% -> 14.83% (-42%)", pair("speed_tube")],
        ["tube volume, VBC -> GPS pipeline", "'significant' (figure only)", pair("pipeline_tube")],
        [
            "control rate, VBC -> pipeline (measured closed loop)",
            "33 -> 25 Hz (0.76x)",
            f"{m['vbc_hz']} -> {m['pipeline_hz']} Hz ({m['rate_ratio']}x)",
        ],
    ]
    res.tables.append(
        (
            f"mitigation beside the paper (volumes in % of the safe starts |px| < B, py 100-250 m, the mean over "
            f"{', '.join(conds)}; the paper's domain and conditions are its own)",
            ["", "paper", "ours"],
            rows,
        )
    )


def _change(a: float | None, b: float | None) -> str:
    return f"{100 * (b - a) / a:+.0f}%" if a and b is not None else "n/a"
