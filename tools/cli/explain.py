"""`workbench explain`: which scene element, removed, saves one start of a controller's closed loop."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import typer

from airsim.infra import defaults
from tools.cli.app import UserError, app, console


def parse_state(text: str) -> np.ndarray:
    """'px,py,theta' -> (1, 3) finite floats, or one line naming the option."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3 or not np.isfinite(vals).all():
        raise UserError(f"`--state` must be px,py,theta (m, m, deg), three finite numbers; got {text!r}.")
    return np.array([vals])


@app.command("explain")
def explain_command(
    controller: str = typer.Option(..., "--controller", help="saved controller (controller train)"),
    runway: str = typer.Option(defaults.RUNWAY, "--runway", help="runway name or spec file"),
    condition: str = typer.Option("night-clear", "--condition", help="e.g. morning-clear, night-overcast"),
    state: str = typer.Option(..., "--state", help="the start: px,py,theta (m, m, deg)"),
    elements: str = typer.Option(
        "all", "--elements", help="'all' or a comma list of scene elements to remove one at a time"
    ),
    horizon: float = typer.Option(10.0, "--horizon", help="closed-loop horizon [s]"),
    resolution: str = typer.Option(defaults.RESOLUTION_TEXT, "--resolution", help="camera image WxH"),
    out: Path = typer.Option(None, "--out", help="folder for report.md, metrics.json and the culprit frames"),
) -> None:
    """Rerun the closed loop from one start with one scene element removed at a time: which removals save it."""
    from airsim.camera.config import parse_resolution
    from airsim.camera.elements import ELEMENTS
    from airsim.camera.elements import elements as parse_elements
    from airsim.loop.jobs import make_policy
    from airsim.world.conditions import condition as parse_condition
    from airsim.world.runways import runway as get_runway

    x0 = parse_state(state)
    spec = get_runway(runway)
    parse_condition(condition)
    names = (
        ELEMENTS if elements.strip() == "all" else tuple(e.strip() for e in elements.split(",") if e.strip())
    )
    chosen = parse_elements(names)
    if not chosen:
        raise UserError(
            f"`--elements` must be 'all' or name scene elements: {', '.join(ELEMENTS)}; got {elements!r}."
        )
    size = parse_resolution(resolution)
    if not horizon > 0:
        raise UserError(f"`--horizon` must be > 0 [s]; got {horizon:g}.")
    if abs(x0[0, 0]) >= spec.half_width_m:
        raise UserError(
            f"`--state` must start on the runway, |px| < {spec.half_width_m:g} m; got px = {x0[0, 0]:g}."
        )
    policy = make_policy(controller)
    if not getattr(policy, "needs_images", True):
        raise UserError(f"`--controller` must look at images to be explained by renders; got {controller!r}.")
    if out is not None:
        from airsim.infra.outputs import claim_output

        claim_output(
            out, "explain", option="--out", allowed=("report.md", "metrics.json", "*.png"), overwrite=True
        )
    _run(policy, spec, condition, x0, chosen, horizon, size, out)


def _run(
    policy: Any,
    spec: Any,
    condition: str,
    x0: np.ndarray,
    chosen: frozenset[str],
    horizon: float,
    size: tuple[int, int],
    out: Path | None,
) -> None:
    """Explain the start, print the table and, with ``out``, write the report and the culprit frames."""
    from airsim.loop import rollout
    from airsim.taxinet import TrueStateController
    from safety.explain import explain
    from tools.report import StageResult

    truth = rollout.run(TrueStateController(), spec, condition, x0, horizon=horizon)
    att = explain(policy, spec, condition, x0, remove=tuple(chosen), horizon_s=horizon, resolution=size)
    (s,) = att.starts
    px, py, th = s.start
    where = f"{spec.name} {condition} from ({px:g}, {py:g}, {th:g})"
    if not s.failed:
        console.print(f"the vision loop stays on the runway {where}: nothing to explain")
    else:
        console.print(
            f"the vision loop leaves the runway {where}; the true-state loop "
            + ("does too (an edge failure)" if truth.failed[0] else "does not (a vision-caused failure)")
        )
    rows = [[e, "-" if not s.failed else ("no" if s.failed_without[e] else "yes")] for e in att.elements]
    rows += [[f"{g} (together)", "no" if f else "yes"] for g, f in s.failed_without_group.items()]
    verdict = ", ".join(s.saved_by) if s.saved_by else ("unexplained" if s.failed else "-")
    if s.saved_by_group:
        verdict = "no single element; removed together: " + ", ".join(s.saved_by_group)
    res = StageResult(
        metrics={
            "failed": s.failed,
            "true_state_failed": bool(truth.failed[0]),
            "saved_by": list(s.saved_by),
            "saved_by_group": list(s.saved_by_group),
        },
        tables=[
            (f"{where}: does removing each element save the start?", ["element removed", "saves it"], rows)
        ],
        notes=[f"explained by: {verdict}"],
    )
    if out is None:
        from rich.table import Table

        table = Table("element removed", "saves it", title=res.tables[0][0])
        for r in rows:
            table.add_row(*r)
        console.print(table)
        console.print(f"explained by: {verdict}")
        return
    from tools.cli.app import show_result
    from tools.figures.explain import culprits_png

    out.mkdir(parents=True, exist_ok=True)
    if att.frames:
        png = culprits_png(att.frames, out / "culprits.png", f"{where}: culprits")
        res.figures.append(
            ("the culprit outlined in the first frame the CTE estimate is off by 2 m", str(png))
        )
    show_result(res, out, "workbench explain", where)
    console.print(f"explained by: {verdict}")
