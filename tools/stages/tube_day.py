"""The tube stage's day section: from which hour does the controller fail? (``day.json``, ``day.png``).

The shipped NRT is swept over the sun hour for a few cloud covers (``reachability.day``): the
failure share of the safe starts, and the vision-caused share beside the true-state loop's
tube. The first hour after ``scan_from_h`` where the failure share reaches ``threshold`` is the
tube's answer; ``confirm_n`` vision-in-the-loop rollouts half an hour either side of it check
it; ``truth_hours`` put as many on the curve itself, away from the crossing, beside the tube's share over
the same starts. A tube trained at presets answers between them by its network's interpolation
(``Tube.anywhere``), so the sweep is kept inside the box its conditions span and the rollouts
are what to trust.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from tools.report import StageResult
from tools.stages.base import Context


class DayConfig(BaseModel):
    """The day sweep of the tube stage (off unless set)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    hours: tuple[float, float] = Field(
        (6.0, 22.0), description="sun hours swept [h] (kept inside the tube's box)"
    )
    step_h: float = Field(0.25, gt=0, description="sweep step [h]")
    clouds: tuple[float, ...] = Field((0.0, 0.9), description="cloud covers, one curve each")
    threshold: float = Field(
        0.10, gt=0, lt=1, description="failure share of the safe starts that counts as failing"
    )
    scan_from_h: float = Field(12.0, description="the crossing is the first one at or after this hour")
    confirm_n: int = Field(
        10, ge=0, description="rollouts half an hour either side of each crossing (0: none)"
    )
    truth_hours: tuple[float, ...] = Field(
        (),
        description="hours where `truth_n` rollouts per cloud check the curve itself, away from the crossing "
        "(points on day.png; a table of the tube's failure share against theirs, over the same starts)",
    )
    truth_n: int | None = Field(
        None, ge=0, description="rollouts at each truth hour and cloud (unset: `confirm_n`)"
    )
    design_n: int = Field(
        0,
        ge=0,
        description="conditions of a seeded Sobol design over `hours` x the clouds' range on which an NRT of "
        "the continuum is trained for the sweep (policy samples on `design_grid`, trained as the shipped NRT); "
        "0: sweep the shipped tube, which answers between its presets by interpolation only",
    )
    design_grid: tuple[int, int, int] = Field(
        (11, 3, 11), description="policy-sample grid (px, py, theta) per design condition"
    )
    focus_hours: tuple[float, float] | None = Field(
        None,
        description="a band of hours inside `hours` where the design adds `focus_n` points (the failure set "
        "moves within ~0.1 h at dusk: docs/day.md)",
    )
    focus_n: int = Field(0, ge=0, description="design points added over `focus_hours` x the clouds' range")
    seed: int = Field(0, ge=0, description="seed of the design's scrambling")

    @model_validator(mode="after")
    def _focus_inside_the_day(self) -> DayConfig:
        f = self.focus_hours
        if (f is None) != (self.focus_n == 0) or (
            f is not None and not self.hours[0] <= f[0] <= f[1] <= self.hours[1]
        ):
            raise ValueError(
                f"`focus_hours` must be a band [h0, h1] inside `hours` {list(self.hours)} given with `focus_n` > 0; "
                f"got focus_hours={list(f) if f else None}, focus_n={self.focus_n}"
            )
        return self

    @model_validator(mode="after")
    def _truth_inside_the_day(self) -> DayConfig:
        outside = [h for h in self.truth_hours if not self.hours[0] <= h <= self.hours[1]]
        if outside:
            raise ValueError(f"`truth_hours` must lie inside `hours` {list(self.hours)}; got {outside[0]:g}")
        return self

    @property
    def truth_rollouts(self) -> int:
        """Rollouts at each truth hour and cloud: ``truth_n``, or ``confirm_n`` where it is unset."""
        return self.confirm_n if self.truth_n is None else self.truth_n


def _sweep_hours(cfg: DayConfig, box: tuple[tuple[float, float], ...]) -> np.ndarray:
    lo, hi = max(cfg.hours[0], box[0][0]), min(cfg.hours[1], box[0][1])
    return np.round(np.arange(lo, hi + 1e-9, cfg.step_h), 4)


def continuum_tube(
    model: str, runway: str, cfg: DayConfig, train_config: Any, ctx: Context, workers: int
) -> Any:
    """The NRT of the controller over the day: policy samples on the design, trained as the shipped NRT."""
    from reachability import train
    from reachability.condition_design import ConditionRange
    from reachability.vision_samples import sample_policy

    design = ConditionRange(
        cfg.hours,
        (min(cfg.clouds), max(cfg.clouds)),
        n=cfg.design_n,
        seed=cfg.seed,
        focus_hours=cfg.focus_hours,
        focus_n=cfg.focus_n,
    )
    samples = sample_policy(model, runway, [], ctx.stage_dir / "day_policy", grid=cfg.design_grid,
                            condition_range=design, workers=workers, overwrite=True)  # fmt: skip
    return train(samples, train_config, out=ctx.stage_dir / "day_nrt", resume=True, stale="restart")


def day_section(
    tube: Any, ctrl: Any, cfg: DayConfig, ctx: Context, res: StageResult, continuum: Any = None
) -> None:
    """Sweep the tube (``continuum``: the NRT of the day, where one was trained) over the day, find the crossing
    hours, confirm them by rollouts; write day.json and day.png."""
    from reachability.day import confirm_crossing, crossing_hour, day_curve, true_state_tube
    from tools.figures.day import day_png

    t0 = time.perf_counter()
    tube = continuum if continuum is not None else tube
    anywhere = tube if tube.continuous else tube.anywhere()
    box = anywhere.condition_box()
    hours = _sweep_hours(cfg, box)
    clouds = [round(min(max(c, box[1][0]), box[1][1]), 4) for c in cfg.clouds]
    curve = day_curve(anywhere, hours, clouds, true_state_tube(tube.domain.runway))
    crossing = {c: crossing_hour(hours, curve.failure[c], cfg.threshold, cfg.scan_from_h) for c in clouds}
    sweep_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    confirm = (
        confirm_crossing(anywhere, ctrl, crossing, cfg.confirm_n, workers=0, hours_range=box[0])
        if cfg.confirm_n
        else []
    )
    on_curve = _curve_truth(anywhere, ctrl, cfg, clouds, box[0])
    doc: dict[str, Any] = {
        "curve": curve.to_json(),
        "threshold": cfg.threshold,
        "scan_from_h": cfg.scan_from_h,
        "crossing_hour": {f"{c:g}": h for c, h in crossing.items()},
        "confirm": confirm,
        "truth": on_curve,
        "tube_trained_on": f"a design of {len(tube.conditions)} conditions over the day"
        if tube.continuous
        else f"presets {', '.join(tube.conditions)}",
        "condition_box": [list(b) for b in box],
        "sweep_s": round(sweep_s, 2),
        "confirm_s": round(time.perf_counter() - t1, 2),
    }
    (ctx.stage_dir / "day.json").write_text(json.dumps(doc, indent=2))
    fig = day_png(
        doc["curve"],
        confirm + on_curve,
        ctx.stage_dir / "day.png",
        threshold=cfg.threshold,
        crossing=doc["crossing_hour"],
        title=f"{'the NRT of the day' if tube.continuous else 'the shipped NRT over the day'} "
        f"({doc['tube_trained_on']}); points: rollouts either side of the crossing"
        + (" and at the truth hours" if on_curve else ""),
    )
    res.figures.append(
        (
            "the day as a curve: failure and vision-caused shares against the sun hour",
            str(fig.relative_to(ctx.run_dir)),
        )
    )
    res.metrics["day_tube"] = doc["tube_trained_on"]
    _tables(crossing, confirm, on_curve, cfg, hours, tube.continuous, res)
    res.metrics["day_seconds"] = round(time.perf_counter() - t0, 1)


def _tables(
    crossing: dict[float, float | None],
    confirm: list[dict[str, Any]],
    on_curve: list[dict[str, Any]],
    cfg: DayConfig,
    hours: np.ndarray,
    continuous: bool,
    res: StageResult,
) -> None:
    """The crossing table, and the truth hours' where there are any."""
    rows = _crossing_rows(crossing, confirm, cfg, continuous, res)
    res.tables.append(
        (
            f"from which hour does it fail: the first hour after {cfg.scan_from_h:g} h where the NRT's failure share "
            f"of the safe starts reaches {100 * cfg.threshold:g}% (swept every {cfg.step_h:g} h over "
            f"{hours[0]:g}-{hours[-1]:g} h), and {cfg.confirm_n} vision-in-the-loop rollouts either side of it",
            [
                "cloud",
                "crossing hour (tube)",
                "rollouts either side (failed of safe starts, 95% CI)",
                "confirmed",
            ],
            rows,
        )
    )
    if on_curve:
        res.tables.append(
            (
                f"the curve against {cfg.truth_rollouts} vision-in-the-loop rollouts a point at the truth hours: the "
                "tube's failure share over the rollouts' safe starts beside theirs (95% CI)",
                ["cloud", "hour", "tube", "rollouts failed", "vision-caused", "tube inside the CI"],
                truth_rows(on_curve, res),
            )
        )


def curve_points(
    hours: tuple[float, ...], clouds: list[float], hours_range: tuple[float, float]
) -> list[tuple[float, float]]:
    """(hour, cloud) for each truth hour and cloud, the hour kept inside the tube's box (repeats dropped)."""
    lo, hi = hours_range
    return list(dict.fromkeys((round(min(max(h, lo), hi), 3), c) for c in clouds for h in hours))


def _curve_truth(
    tube: Any, ctrl: Any, cfg: DayConfig, clouds: list[float], hours_range: tuple[float, float]
) -> list[dict[str, Any]]:
    """Rollouts at the truth hours (``TruthPoint.to_json``, other starts than the crossing's); none unless asked."""
    from reachability.day import day_truth

    points = curve_points(cfg.truth_hours, clouds, hours_range)
    if not points or not cfg.truth_rollouts:
        return []
    truth, _ = day_truth(tube, ctrl, points, cfg.truth_rollouts, seed=2, workers=0)
    return [p.to_json() for p in truth]


def truth_rows(points: list[dict[str, Any]], res: StageResult) -> list[list[Any]]:
    """Table rows of the truth points: is the tube's failure share inside the rollouts' 95% interval? The count
    of those that are goes into the metrics."""
    rows, inside = [], 0
    for p in points:
        lo, hi = p["failed_ci95"]
        tube = p["tube_share_of_these_starts"]
        ok = lo <= tube <= hi
        inside += ok
        rows.append(
            [
                f"{p['cloud']:g}",
                f"{p['hour']:g} h",
                f"{100 * tube:.0f}%",
                f"{p['failed']}/{p['n_safe']} [{100 * lo:.0f}%, {100 * hi:.0f}%]",
                f"{p['vision_caused']}/{p['n_safe']}",
                "yes" if ok else "no",
            ]
        )
    res.metrics["day_truth_inside_ci"] = f"{inside}/{len(points)}"
    return rows


def _crossing_rows(
    crossing: dict[float, float | None],
    confirm: list[dict[str, Any]],
    cfg: DayConfig,
    continuous: bool,
    res: StageResult,
) -> list[list[Any]]:
    """Per cloud cover: the crossing hour, its rollouts either side and their verdict (table rows, metrics, notes)."""
    rows = []
    for c, h in crossing.items():
        key = f"{c:g}"
        res.metrics[f"day_crossing_hour[cloud={key}]"] = None if h is None else round(h, 2)
        sides = {p["side"]: p for p in confirm if f"{p['cloud']:g}" == key}
        verdict = _verdict(sides, cfg.threshold)
        res.metrics[f"day_crossing_confirmed[cloud={key}]"] = verdict
        checks = "; ".join(
            f"{p['side']} ({p['hour']:g} h): {p['failed']}/{p['n_safe']} failed, CI {p['failed_ci95']}"
            for p in sides.values()
        )
        res.metrics[f"day_checks[cloud={key}]"] = checks or "-"
        rows.append([key, "never" if h is None else f"{h:.2f} h", checks or "-", verdict])
        if verdict == "no":
            res.notes.append(
                f"Cloud {key}: the rollouts contradict the tube's crossing at {h:.2f} h (an interval of theirs "
                "lies on the wrong side of the threshold)."
                + (
                    ""
                    if continuous
                    else " A tube trained at presets answers between them by its network's interpolation of a "
                    "few points; set `design_n` to sweep an NRT trained over the day (docs/day.md)."
                )
            )
        elif verdict == "inconclusive":
            res.notes.append(
                f"Cloud {key}: {cfg.confirm_n} rollouts a side neither confirm nor contradict the crossing at "
                f"{h:.2f} h (their intervals hold the threshold); more rollouts (`confirm_n`) would decide."
            )
    return rows


def _verdict(sides: dict[str, dict[str, Any]], threshold: float) -> str:
    """``yes`` when the rollouts before the crossing fail less often than ``threshold`` and those after at least as
    often (point estimates); ``no`` when an interval says otherwise (before's lower bound at or over the
    threshold, or after's upper bound under it); ``inconclusive`` between; ``-`` without rollouts."""
    if set(sides) != {"before", "after"}:
        return "-"
    before, after = sides["before"], sides["after"]
    if before["failed_share"] < threshold <= after["failed_share"]:
        return "yes"
    if before["failed_ci95"][0] >= threshold or after["failed_ci95"][1] < threshold:
        return "no"
    return "inconclusive"
