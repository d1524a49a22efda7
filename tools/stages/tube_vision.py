"""The tube stage's opening: vision-caused failures per condition, the paper's day/night directions, its Fig. 4.

The vision loop's truth rollouts (the stage's verification) are reused; the true-state loop is
rolled out from the same starts (no rendering), and with ``directions`` each of the two
conditions' starts is rolled out under the other (one vision rollout a start). Writes
``vision_caused.json`` (``reachability.vision_caused.save_json``), ``directions.json``, the
slices with the starts on them and one ``fig4_*.png`` per direction that has a start.
"""

from __future__ import annotations

import json
import time
from typing import TYPE_CHECKING, Any

from tools.report import StageResult
from tools.stages.base import Context

if TYPE_CHECKING:
    from reachability import ReachableSet, Verification
    from reachability.directions import Direction
    from reachability.vision_caused import VisionCaused


def _ci(ci: tuple[float, float]) -> str:
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def _md_table(title: str, columns: list[str], rows: list[list[Any]]) -> str:
    lines = [f"**{title}**", "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return "\n".join(lines + ["| " + " | ".join(str(v) for v in r) + " |" for r in rows])


def _sets_table(sets: dict[str, VisionCaused], metrics: dict[str, Any]) -> str:
    """Per condition: vision fails, true state fails, vision-caused share with its interval; also as metrics."""
    rows = []
    for c, s in sets.items():
        share = "n/a" if s.n_safe == 0 else f"{100 * s.share:.1f}%"
        rows.append(
            [
                c,
                f"{s.n_vision_failed}/{s.n_safe}",
                f"{s.n_true_failed}/{s.n_safe}",
                f"{s.n_vision_caused}/{s.n_safe}",
                share,
                _ci(s.ci),
            ]
        )
        metrics[f"vision_failed[{c}]"] = f"{s.n_vision_failed}/{s.n_safe}"
        metrics[f"true_state_failed[{c}]"] = f"{s.n_true_failed}/{s.n_safe}"
        metrics[f"vision_caused[{c}]"] = f"{s.n_vision_caused}/{s.n_safe}"
        metrics[f"vision_caused_share[{c}]"] = round(s.share, 4)
        metrics[f"vision_caused_ci95[{c}]"] = _ci(s.ci)
    return _md_table(
        "vision-caused failures: of the safe starts the truth rollouts scored (uniform, |px| < B, py 100-250 m), "
        "those the vision loop fails from and the true-state loop (the P-controller on the true state) does "
        "not, from the same starts; two-sided 95% Clopper-Pearson",
        ["condition", "vision fails", "true state fails", "vision-caused", "share", "95% CI"],
        rows,
    )


def _directions_table(
    pair: tuple[str, str], dirs: tuple[Direction, Direction], metrics: dict[str, Any]
) -> str:
    """The two directions side by side with the paper's (its Fig. 4 and night slices)."""
    paper = {
        0: "exists (Fig. 4): a side-stripe marking mistaken for the centreline by day, too dark to mislead at "
        "night; the night tube is smaller bottom-right",
        1: "exists (Fig. 4): at night the centreline cannot be seen; the night tube is slightly larger top-left",
    }
    rows = []
    for i, d in enumerate(dirs):
        key = f"{d.fails} not {d.holds}"
        n_true_safe = int((~d.true_failed).sum())
        rows.append(
            [f"fails {d.fails}, holds {d.holds}", f"{d.count}/{d.n_pool}", _ci(d.ci), n_true_safe, paper[i]]
        )
        metrics[f"fails_only[{key}]"] = f"{d.count}/{d.n_pool}"
        metrics[f"fails_only_ci95[{key}]"] = _ci(d.ci)
    return _md_table(
        f"the paper's directions from the same starts ({pair[0]}'s and {pair[1]}'s truth starts, each rolled "
        "out under both conditions); vision loop; two-sided 95% Clopper-Pearson",
        ["direction", "starts", "95% CI", "of them the true state holds", "paper"],
        rows,
    )


def _fig4(d: Direction, ctrl: Any, tube: ReachableSet, ctx: Context, res: StageResult, frames: int) -> str:
    """One direction's Fig. 4 panel (``fig4_fails-<condition>.png``), or a note saying none was found."""
    from reachability.directions import fig4_runs, pick
    from tools.figures.fig4 import fig4_pair_png

    key = f"{d.fails} not {d.holds}"
    x0 = pick(d)
    if x0 is None:
        res.metrics[f"fig4_start[{key}]"] = "none"
        return (
            f"No start fails under {d.fails} and holds under {d.holds}: 0 of the {d.n_pool} pooled starts, "
            f"95% CI {_ci(d.ci)}; no Fig. 4 panel for this direction at this size."
        )
    start = f"px={x0[0]:.2f} m, py={x0[1]:.1f} m, theta={x0[2]:.1f} deg"
    res.metrics[f"fig4_start[{key}]"] = start
    trajs, true = fig4_runs(ctrl, tube.domain.runway, x0, (d.fails, d.holds), tube.domain.horizon_s)
    title = f"fails under {d.fails}, holds under {d.holds}, from {start}"
    out = fig4_pair_png(
        trajs, ctx.stage_dir / f"fig4_fails-{d.fails}.png", true=true, title=title, n_frames=frames
    )
    res.figures.append(
        (
            f"Fig. 4 regenerated: {title} (paths from above; frames along each)",
            str(out.relative_to(ctx.run_dir)),
        )
    )
    return ""


def vision_section(
    tube: ReachableSet,
    truth: Verification,
    model: str,
    ctrl: Any,
    cfg: Any,
    ctx: Context,
    res: StageResult,
) -> None:
    """Open the stage's report with the vision-caused failures (and, with ``cfg.directions``, the directions)."""
    from airsim.loop.jobs import CHUNK
    from reachability.directions import crossed
    from reachability.vision_caused import save_json, true_state_failed, vision_caused
    from tools.figures.vision_caused import vision_caused_slices_png

    t0 = time.perf_counter()
    B, T = tube.domain.half_width_m, tube.domain.horizon_s
    true_failed = true_state_failed(truth, T)
    sets = vision_caused(truth, true_failed, B)
    save_json(sets, ctx.stage_dir / "vision_caused.json")
    opening = [_sets_table(sets, res.metrics)]
    conds = list(truth.states)
    fig = vision_caused_slices_png(
        tube,
        conds,
        truth.states,
        truth.failed,
        true_failed,
        ctx.stage_dir / "vision_caused.png",
        py=cfg.slice_py,
    )
    res.figures.insert(
        0,
        (
            "vision-caused starts (magenta) apart from the failures the true-state loop shares (black) and the "
            f"held starts (green), over the NRT's slice at py = {cfg.slice_py:g} m",
            str(fig.relative_to(ctx.run_dir)),
        ),
    )
    if cfg.directions:
        pair = tuple(cfg.directions)
        # one chunk a condition runs on one worker anyway: in this process it skips the spawn (~3 s a call)
        one_chunk = max(len(x) for x in truth.states.values()) <= CHUNK
        policy, workers = (ctrl, 0) if one_chunk else (model, cfg.workers)
        dirs = crossed(truth, policy, pair, true_failed, B, T, workers=workers)
        (ctx.stage_dir / "directions.json").write_text(json.dumps([d.to_json() for d in dirs], indent=2))
        opening.append(_directions_table(pair, dirs, res.metrics))
        opening += [n for n in (_fig4(d, ctrl, tube, ctx, res, cfg.fig4_frames) for d in dirs) if n]
    res.metrics["vision_caused_seconds"] = round(time.perf_counter() - t0, 1)
    res.notes[:0] = opening
