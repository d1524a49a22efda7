"""Stage `explain`: the scene element behind each vision-caused failure of the tube's truth rollouts.

Reads ``tube/vision_caused.json`` (per condition, the starts from which the vision loop fails
and the true-state loop does not), reruns the controller's closed loop from at most
``max_starts`` of them per condition with one scene element removed at a time
(``safety.explain``), and reports which removals save them, with a gallery of the culprits.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from airsim.camera.elements import ELEMENTS
from airsim.infra import defaults
from tools import headlines
from tools.report import StageResult
from tools.stages.base import Bench, Context, Stage, StudyError

VISION_CAUSED = "vision_caused.json"  # the tube stage's file of vision-caused failures


class ExplainStageConfig(BaseModel):
    """How many vision-caused failures to explain per condition, and with which removals."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_starts: int = Field(
        5, ge=1, description="vision-caused failures explained per condition (a seeded choice when more)"
    )
    elements: tuple[str, ...] = Field(ELEMENTS, min_length=1, description="airsim.camera.elements.ELEMENTS")
    horizon_s: float = Field(10.0, gt=0, description="the closed loop's horizon, as the tube's rollouts")
    resolution: tuple[int, int] = Field(defaults.RESOLUTION, description="as the tube's truth rollouts")
    error_m: float = Field(
        2.0, gt=0, description="the gallery's frame: first CTE estimate error past this [m]"
    )
    gallery_n: int = Field(6, ge=0, description="culprit frames drawn per condition")
    runway: str | None = Field(None, description="default: the tube's (its truth rollouts')")
    seed: int = 0


def vision_caused(ctx: Context) -> tuple[Path, dict[str, Any]]:
    """The tube stage's vision-caused failures: the file and its table of conditions."""
    tube = ctx.upstream.get("tube")
    if tube is None:
        raise StudyError("this stage needs the `tube` stage before it in the study file.")
    name = tube.artifacts.get("vision_caused")
    path = ctx.run_dir / name if name else ctx.run_dir / "tube" / VISION_CAUSED
    if not path.is_file():
        raise StudyError(
            f"the explain stage reads {path}, the tube's vision-caused failures; run the tube stage."
        )
    return path, json.loads(path.read_text())


def _runway(cfg: ExplainStageConfig, ctx: Context, entry: dict[str, Any]) -> str:
    """The runway of a condition's failures: the entry's, the config's, else the tube's truth rollouts'."""
    if entry.get("runway"):
        return str(entry["runway"])
    if cfg.runway:
        return cfg.runway
    truth = ctx.run_dir / "tube" / "truth" / "verification.json"
    if truth.is_file():
        found = json.loads(truth.read_text()).get("runway")
        if found:
            return str(found)
    raise StudyError("[explain] `runway` must be set: the tube's truth rollouts do not name theirs.")


def chosen_starts(starts: list[list[float]], k: int, seed: int) -> np.ndarray:
    """At most ``k`` of the starts (n, 3), a seeded choice kept in file order."""
    x = np.asarray(starts, np.float64).reshape(-1, 3)
    if len(x) <= k:
        return x
    pick = np.sort(np.random.default_rng(seed).choice(len(x), size=k, replace=False))
    return x[pick]


def run_explain(cfg: ExplainStageConfig, ctx: Context) -> StageResult:
    """Explain vision-caused failures by counterfactual renders: element -> share of the failures its removal saves."""
    from airsim.camera.elements import elements
    from airsim.taxinet import load
    from safety.explain import explain

    elements(cfg.elements)  # one line for an unknown name, before any work
    _, table = vision_caused(ctx)
    ctrl = load(ctx.artifact("controller", "model"))
    res = StageResult()
    found: dict[str, Any] = {}
    columns: list[tuple[str, dict[str, Any], Any]] = []
    for cond, entry in table.items():
        rw = _runway(cfg, ctx, entry)
        x = chosen_starts(entry.get("starts", []), cfg.max_starts, cfg.seed)
        att = None
        if len(x):
            att = explain(
                ctrl,
                rw,
                cond,
                x,
                remove=cfg.elements,
                horizon_s=cfg.horizon_s,
                resolution=cfg.resolution,
                error_m=cfg.error_m,
                gallery=cfg.gallery_n > 0,
            )
            found[cond] = att.to_json()
            _gallery(att, cfg, ctx, res, f"{rw} {cond}")
            shares = att.shares()
            res.metrics[f"explained_share[{cond}]"] = _round(1 - shares["unexplained"])
            res.metrics[f"explained_of[{cond}]"] = f"{len(att.failures)}"
            for element, share in shares.items():
                if element != "unexplained" and share > 0:
                    res.metrics[f"explained_by[{cond}][{element}]"] = _round(share)
            _group_metrics(att, cond, res)
        columns.append((f"{rw} {cond}", entry, att))
    out = ctx.stage_dir / "explain.json"
    out.write_text(json.dumps(found, indent=2))
    res.artifacts["explanations"] = str(out.relative_to(ctx.run_dir))
    res.tables.append(_table(columns, cfg))
    res.notes.append(
        "An element explains a failure when the closed loop from the same start, rendered without it, stays "
        "on the runway for the whole horizon. A failure several removals save counts once for each, so a "
        "column's shares may sum past 100%; 'unexplained' is the share no single removal saves. Those are "
        "rerun with groups removed together (safety.explain.GROUPS); a group's row counts only them. Shares "
        "are over the examined failures the default loop reproduces."
    )
    return res


def _group_metrics(att: Any, cond: str, res: StageResult) -> None:
    """The share of the failures explained once groups removed together count too, and each group's share."""
    n = len(att.failures)
    if not n:
        return
    groups = att.group_counts()
    res.metrics[f"explained_with_groups_share[{cond}]"] = _round(1 - groups["unexplained"] / n)
    for g, k in groups.items():
        if g != "unexplained" and k:
            res.metrics[f"explained_by_group[{cond}][{g}]"] = _round(k / n)


def _round(v: float) -> float | None:
    return None if v != v else round(v, 3)  # NaN (nothing examined) is None in metrics


def _table(
    columns: list[tuple[str, dict[str, Any], Any]], cfg: ExplainStageConfig
) -> tuple[str, list[str], list[list[Any]]]:
    """Rows: the counts, then each element and 'unexplained', then the groups; a column per runway and condition."""
    from safety.explain import GROUPS

    def cell(att: Any, key: str) -> str:
        if att is None or not att.failures:
            return "-"
        k, n = att.counts()[key], len(att.failures)
        return f"{k}/{n} ({100 * k / n:.0f}%)"

    def gcell(att: Any, key: str) -> str:
        if att is None or not att.failures:
            return "-"
        k, n = att.group_counts().get(key, 0), len(att.failures)
        return f"{k}/{n} ({100 * k / n:.0f}%)"

    rows: list[list[Any]] = [
        [
            "vision-caused failures (tube)",
            *[e.get("n_vision_caused", len(e.get("starts", []))) for _, e, _ in columns],
        ],
        ["examined", *[0 if a is None else len(a.starts) for _, _, a in columns]],
        ["reproduced by the default loop", *[0 if a is None else len(a.failures) for _, _, a in columns]],
    ]
    rows += [[f"without {el}", *[cell(a, el) for _, _, a in columns]] for el in cfg.elements]
    rows.append(["unexplained", *[cell(a, "unexplained") for _, _, a in columns]])
    for g in GROUPS:
        rows.append([f"... of those, saved by removing {g} together", *[gcell(a, g) for _, _, a in columns]])
    rows.append(["unexplained by any removal", *[gcell(a, "unexplained") for _, _, a in columns]])
    title = (
        f"vision-caused failures explained by counterfactual renders (at most {cfg.max_starts} a condition): "
        "the share of them each removal saves"
    )
    return title, ["", *[name for name, _, _ in columns]], rows


def _gallery(att: Any, cfg: ExplainStageConfig, ctx: Context, res: StageResult, label: str) -> None:
    """One PNG of culprit frames for the condition, if any failure was explained."""
    from tools.figures.explain import culprits_png

    frames = att.frames[: cfg.gallery_n]
    if not frames:
        return
    png = culprits_png(frames, ctx.stage_dir / f"culprits_{att.condition}.png", f"{label}: culprits")
    res.figures.append(
        (
            f"{label}: the first frame where the CTE estimate's error passes {cfg.error_m:g} m, the culprit "
            "outlined (the pixels that change without it), beside the frame without it",
            str(png.relative_to(ctx.run_dir)),
        )
    )


STAGE = Stage(
    "explain",
    ExplainStageConfig,
    ("tube", "controller"),
    run_explain,
    expected_s=7,
    headline=headlines.EXPLAIN,
    benches=(
        Bench("day_failures", "the vision-caused day failures on all five runways, and what causes them"),
    ),
)
