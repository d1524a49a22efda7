"""Day failures of the real controller on all five runways: how many the camera causes, and what causes them.

Per runway (KMWH, KATL, PAEI, KEWR, KSFO) and day condition (morning-clear, morning-overcast,
evening-clear), ``N_STARTS`` uniform safe starts (``|px| < B``, ``py`` in [100, 250] m,
``theta`` in [-30, 30] deg; seeded per runway, the same starts under each condition) are rolled
out twice for ``HORIZON_S``: the vision loop of the controller (default: the quickstart's,
``runs/quickstart/controller/model``; ``WORKBENCH_CONTROLLER`` overrides) and the true-state loop.
A start the vision loop fails from and the true-state loop holds is *vision-caused*
(``reachability.vision_caused.classify``, share with its two-sided 95% Clopper-Pearson interval).
Every vision-caused failure is then explained (``safety.explain``): rerun once per removed scene
element; the removals that save it. The frame where each failure's estimate first errs by more
than 2 m is kept for the gallery (``tools/figures/day_failures.py``).

Each runway's cells are saved to ``runs/bench/day_failures/<RUNWAY>.json`` (+ ``.npz`` frames),
keyed on the weights' digest and the size, so the work splits into runs of a few runways
(``python -m tools.bench.day_failures KATL KEWR``) and ``python -m tools.bench day_failures``
reports from what is saved, computing only what is missing.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from airsim.camera.elements import ELEMENTS
from safety.explain import GROUPS

RUNWAYS = ("KMWH", "KATL", "PAEI", "KEWR", "KSFO")
TRAINED_ON = ("KMWH",)  # the quickstart controller's training runway
CONDITIONS = ("morning-clear", "morning-overcast", "evening-clear")
N_STARTS = 50  # per runway and condition: a 0 of 50 bounds the share below 7.1% (two-sided 95%)
QUICK_STARTS = 4
SEED = 0
HORIZON_S = 10.0
RESOLUTION = (360, 200)
WORKERS = 2
DEFAULT_CONTROLLER = Path("runs/quickstart/controller/model")
JOINT = GROUPS  # removed together, for the failures no single removal saves (safety.explain)


def controller(path: Path | None = None) -> Path:
    """The controller studied: ``path``, else ``WORKBENCH_CONTROLLER``, else the quickstart's (read only)."""
    from airsim.infra.errors import MissingInput

    model = path or Path(os.environ.get("WORKBENCH_CONTROLLER", str(DEFAULT_CONTROLLER)))
    if not model.with_suffix(".pt").exists():
        raise MissingInput(f"no controller at {model}: run `make demo` first or set WORKBENCH_CONTROLLER.")
    return model


def day_starts(runway: str, n: int, seed: int = SEED) -> np.ndarray:
    """``n`` starts (n, 3) uniform over the runway's safe box |px| < B, py [100, 250] m, theta [-30, 30] deg."""
    from airsim.world.runways import runway as spec_of

    B = spec_of(runway).half_width_m
    rng = np.random.default_rng([seed, RUNWAYS.index(runway) if runway in RUNWAYS else len(RUNWAYS)])
    return rng.uniform([-B, 100.0, -30.0], [B, 250.0, 30.0], (n, 3))


_POLICIES: dict[str, Any] = {}  # a worker's loaded controller, by path


def cell(item: tuple[int, str, str, str, np.ndarray]) -> tuple[dict[str, Any], np.ndarray]:
    """One runway and condition: both loops from the starts, then the attribution of the vision-caused ones.

    Returns the record (JSON-able) and the frames (k, H, W, 3) uint8 where each examined failure's
    estimate first errs by more than ``safety.explain.ERROR_M`` (its last frame if it never does)."""
    from airsim.camera.sensor import Sensor
    from airsim.loop import rollout
    from airsim.taxinet import load
    from airsim.taxinet.controller import TrueStateController
    from airsim.world.runways import runway as spec_of
    from reachability.vision_caused import classify
    from safety.explain import explain

    _, model, runway, condition, x = item
    t0 = time.perf_counter()
    if model not in _POLICIES:
        _POLICIES[model] = load(model)
    ctrl, spec = _POLICIES[model], spec_of(runway)
    with Sensor(spec, resolution=RESOLUTION) as sensor:
        vis = rollout.run(ctrl, spec, condition, x, horizon=HORIZON_S, sensor=sensor)
    true = rollout.run(TrueStateController(), spec, condition, x, horizon=HORIZON_S)
    vc = classify(condition, x, vis.failed, true.failed, spec.half_width_m)
    rollout_s = time.perf_counter() - t0
    att, frames = None, np.zeros((0, RESOLUTION[1], RESOLUTION[0], 3), np.uint8)
    joint: dict[str, list[bool]] = {}
    if len(vc.starts):
        att = explain(
            ctrl, spec, condition, vc.starts, horizon_s=HORIZON_S, resolution=RESOLUTION, gallery=False
        )
        with Sensor(spec, resolution=RESOLUTION) as sensor:
            at = [s.error_state or _last_state(vis, x, s.start) for s in att.starts]
            frames = np.stack([sensor.render(s, condition) for s in at])
        rest = [s for s in att.failures if not s.saved_by]
        joint = {g: [not s.failed_without_group.get(g, True) for s in rest] for g in JOINT} if rest else {}
    record = {
        "runway": runway,
        "condition": condition,
        "starts": np.round(x, 4).tolist(),
        "vision_failed": vis.failed.tolist(),
        "true_failed": true.failed.tolist(),
        "vision_caused": vc.to_json(),
        "attribution": None if att is None else att.to_json(),
        "joint": joint,  # group -> per unexplained failure (in order), whether removing the group saves it
        "rollout_s": round(rollout_s, 2),
        "explain_s": round(time.perf_counter() - t0 - rollout_s, 2),
    }
    return record, frames


def _last_state(tr: Any, x: np.ndarray, start: tuple[float, float, float]) -> tuple[float, ...]:
    """The last recorded state of the rollout that began at ``start`` (for a failure whose error never passed)."""
    i = int(np.argmin(np.abs(x - np.asarray(start)).sum(axis=1)))
    return tuple(float(v) for v in tr.states[i, int(tr.last_index[i])])


def _folder(quick: bool, model: Path | None = None) -> Path:
    """The cells' folder: ``day_failures`` for the default controller, ``day_failures-<digest>`` for another."""
    from tools.bench.common import RESULTS, weights_digest

    name = "day_failures_quick" if quick else "day_failures"
    if model is not None and Path(model) != DEFAULT_CONTROLLER:
        name += f"-{weights_digest(model)[:12]}"
    return RESULTS / name


def load_runway(folder: Path, runway: str, model: Path, n: int) -> list[dict[str, Any]] | None:
    """The saved cells of ``runway`` if made from ``model``'s weights at ``n`` starts, else None."""
    from tools.bench.common import weights_digest

    doc = folder / f"{runway}.json"
    if not doc.is_file():
        return None
    saved = json.loads(doc.read_text())
    if saved.get("weights") != weights_digest(model) or saved.get("n_starts") != n:
        return None
    if saved.get("elements") != list(ELEMENTS):  # explained with other (or unrecorded) elements: again
        return None
    cells: list[dict[str, Any]] = saved["cells"]
    return cells


def compute(model: Path, runways: tuple[str, ...], n: int, folder: Path, workers: int = WORKERS) -> None:
    """Roll out and explain every cell of ``runways`` on ``workers`` processes; save each runway's file."""
    from airsim.infra.executors import make_executor
    from tools.bench.common import weights_digest

    items = [
        (i, str(model), r, c, day_starts(r, n))
        for i, (r, c) in enumerate((r, c) for r in runways for c in CONDITIONS)
    ]
    done: dict[int, tuple[dict[str, Any], np.ndarray]] = {}
    t = time.perf_counter()
    make_executor("local", workers=workers).run(cell, items, lambda it, res: done.__setitem__(it[0], res))
    folder.mkdir(parents=True, exist_ok=True)
    for r in runways:
        mine = [done[it[0]] for it in items if it[2] == r]
        doc = {
            "weights": weights_digest(model),
            "controller": str(model),
            "n_starts": n,
            "elements": list(ELEMENTS),
            "seed": SEED,
            "wall_s_all_runways_of_this_run": round(time.perf_counter() - t, 1),
            "cells": [rec for rec, _ in mine],
        }
        np.savez_compressed(folder / f"{r}.npz", **{rec["condition"]: fr for rec, fr in mine})  # type: ignore[arg-type]
        (folder / f"{r}.json").write_text(json.dumps(doc, indent=1))


def _ci(k: int, n: int) -> str:
    from reachability.stats import clopper_pearson

    lo, hi = clopper_pearson(k, n) if n else (0.0, 1.0)
    return f"[{100 * lo:.1f}, {100 * hi:.1f}]"


def _counts(cells: list[dict[str, Any]]) -> dict[str, Any]:
    """Summed counts of cells: safe starts, both loops' failures, vision-caused, reproduced, explained, per element."""
    out: dict[str, Any] = {"n_safe": 0, "vision_failed": 0, "true_failed": 0, "vision_caused": 0}
    out.update(
        {
            "reproduced": 0,
            "explained": 0,
            "by": dict.fromkeys(ELEMENTS, 0),
            "only": dict.fromkeys(ELEMENTS, 0),
        }
    )
    out["joint"] = dict.fromkeys(JOINT, 0)  # unexplained failures each group, removed whole, saves
    out["any_group"] = 0  # unexplained failures some group saves (each counted once)
    for c in cells:
        vc = c["vision_caused"]
        out["n_safe"] += vc["n_safe"]
        out["vision_failed"] += vc["n_vision_failed"]
        out["true_failed"] += vc["n_true_failed"]
        out["vision_caused"] += vc["n_vision_caused"]
        for name, saved in c.get("joint", {}).items():
            out["joint"][name] += sum(saved)
        out["any_group"] += sum(map(any, zip(*c.get("joint", {}).values(), strict=True)))
        for s in (c["attribution"] or {}).get("starts", []):
            if not s["failed"]:
                continue
            out["reproduced"] += 1
            out["explained"] += bool(s["saved_by"])
            for e in s["saved_by"]:
                out["by"][e] += 1
            if len(s["saved_by"]) == 1:
                out["only"][s["saved_by"][0]] += 1
    return out


def _elements_cell(k: dict[str, Any]) -> str:
    """The elements that save any failure, most first: ``name k`` each."""
    ranked = sorted(((v, e) for e, v in k["by"].items() if v), reverse=True)
    return ", ".join(f"{e} {v}" for v, e in ranked) or "-"


def cell_rows(cells: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """One row per runway and condition, then one per runway over its conditions, then all."""
    columns = [
        "runway", "condition", "vision fails", "true state fails", "vision-caused", "share %",
        "95% CI %", "explained / reproduced", "saved by (failures)",
    ]  # fmt: skip

    def row(runway: str, condition: str, group: list[dict[str, Any]]) -> list[Any]:
        k = _counts(group)
        n = k["n_safe"]
        return [
            runway, condition, f"{k['vision_failed']}/{n}", f"{k['true_failed']}/{n}",
            f"{k['vision_caused']}/{n}", round(100 * k["vision_caused"] / n, 1) if n else None,
            _ci(k["vision_caused"], n), f"{k['explained']}/{k['reproduced']}", _elements_cell(k),
        ]  # fmt: skip

    runways = list(dict.fromkeys(c["runway"] for c in cells))
    rows = [row(c["runway"], c["condition"], [c]) for c in cells]
    rows += [row(r, "all three", [c for c in cells if c["runway"] == r]) for r in runways]
    rows.append(row("all", "all three", cells))
    return columns, rows


def attribution_rows(cells: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """Element -> the reproduced vision-caused failures its removal saves, per runway and in all."""
    runways = list(dict.fromkeys(c["runway"] for c in cells))
    per = {r: _counts([c for c in cells if c["runway"] == r]) for r in runways}
    total = _counts(cells)
    columns = ["element", *runways, "all", "share of all %", "the only saver"]
    rows: list[list[Any]] = [
        ["reproduced failures", *[per[r]["reproduced"] for r in runways], total["reproduced"], 100.0, "-"]
    ]
    n = max(total["reproduced"], 1)
    for e in total["by"]:
        rows.append(
            [
                e,
                *[per[r]["by"][e] for r in runways],
                total["by"][e],
                round(100 * total["by"][e] / n, 1),
                total["only"][e],
            ]
        )
    unexplained = {r: per[r]["reproduced"] - per[r]["explained"] for r in runways}
    u = total["reproduced"] - total["explained"]
    rows.append(["unexplained", *unexplained.values(), u, round(100 * u / n, 1), "-"])
    for name in JOINT:
        k = total["joint"][name]
        rows.append(
            [
                f"unexplained, saved by {name}",
                *[per[r]["joint"][name] for r in runways],
                k,
                round(100 * k / n, 1),
                "-",
            ]
        )
    return columns, rows


def summary(cells: list[dict[str, Any]], model: str, n: int) -> dict[str, Any]:
    """The JSON summary: per cell and per runway the counts and the share's interval, and the attribution in all."""
    from reachability.stats import clopper_pearson

    def entry(group: list[dict[str, Any]]) -> dict[str, Any]:
        k = _counts(group)
        k["share"] = k["vision_caused"] / k["n_safe"] if k["n_safe"] else None
        k["ci95"] = list(clopper_pearson(k["vision_caused"], k["n_safe"])) if k["n_safe"] else [0.0, 1.0]
        k["explained_share"] = k["explained"] / k["reproduced"] if k["reproduced"] else None
        return k

    runways = list(dict.fromkeys(c["runway"] for c in cells))
    return {
        "controller": model,
        "n_starts_per_cell": n,
        "seed": SEED,
        "horizon_s": HORIZON_S,
        "cells": {f"{c['runway']} {c['condition']}": entry([c]) for c in cells},
        "runways": {r: entry([c for c in cells if c["runway"] == r]) for r in runways},
        "all": entry(cells),
        "seconds": {f"{c['runway']} {c['condition']}": [c["rollout_s"], c["explain_s"]] for c in cells},
    }


def run(quick: bool = False, runways: tuple[str, ...] = RUNWAYS, model: Path | None = None) -> dict[str, Any]:
    """Compute the missing runways of ``runways``, then report every one of them; returns the summary."""
    from tools.bench.common import report

    model, n = controller(model), (QUICK_STARTS if quick else N_STARTS)
    folder = _folder(quick, model)
    missing = tuple(r for r in runways if load_runway(folder, r, model, n) is None)
    if missing:
        compute(model, missing, n, folder)
    cells = [c for r in runways for c in (load_runway(folder, r, model, n) or [])]
    out = summary(cells, str(model), n)
    columns, rows = cell_rows(cells)
    name = "day_failures_quick" if quick else "day_failures"
    report(name, columns, rows, extra={"summary": out})
    a_columns, a_rows = attribution_rows(cells)
    report(f"{name}_attribution", a_columns, a_rows)
    return out


DAY = ("morning-clear", "morning-overcast")


def seed_row(label: str, cells: list[dict[str, Any]]) -> list[Any]:
    """One controller: vision-caused by day and at evening, explained alone and with the groups, the top savers."""
    row: list[Any] = [label]
    for part in (DAY, ("evening-clear",)):
        k = _counts([c for c in cells if c["condition"] in part])
        n = max(k["reproduced"], 1)
        row += [
            f"{k['vision_caused']}/{k['n_safe']}",
            f"{100 * k['explained'] / n:.0f}",
            f"{100 * (k['explained'] + k['any_group']) / n:.0f}",
            _elements_cell(k),
        ]
    return row


SEED_COLUMNS = [
    "controller", "day: vision-caused", "explained alone %", "with groups %", "day savers",
    "evening: vision-caused", "explained alone %", "with groups %", "evening savers",
]  # fmt: skip


def run_seeds(controllers: list[Path], quick: bool = False) -> list[list[Any]]:
    """``run`` for each controller (its own cells' folder), then one row each: the spread over training seeds."""
    from tools.bench.common import report

    rows = []
    for model in controllers:
        run(quick=quick, model=model)
        n = QUICK_STARTS if quick else N_STARTS
        cells = [c for r in RUNWAYS for c in (load_runway(_folder(quick, model), r, model, n) or [])]
        rows.append(seed_row(str(model), cells))
    report("day_failures_quick_seeds" if quick else "day_failures_seeds", SEED_COLUMNS, rows)
    return rows


def main(argv: list[str] | None = None) -> None:
    """``python -m tools.bench.day_failures [RUNWAY ...] [--quick]``: compute (and report) some runways only."""
    parser = argparse.ArgumentParser(prog="python -m tools.bench.day_failures", description=__doc__)
    parser.add_argument("runways", nargs="*", default=list(RUNWAYS), help=", ".join(RUNWAYS))
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_STARTS} starts a cell")
    parser.add_argument(
        "--controllers",
        default="",
        help="comma list of controllers (training seeds): one row each, all runways",
    )
    args = parser.parse_args(argv)
    if args.controllers:
        run_seeds([Path(c) for c in args.controllers.split(",") if c], quick=args.quick)
        return
    bad = [r for r in args.runways if r not in RUNWAYS]
    if bad:
        parser.error(f"unknown runway {bad[0]!r}; valid: {', '.join(RUNWAYS)}")
    run(quick=args.quick, runways=tuple(args.runways))


if __name__ == "__main__":
    main()
