"""Detector data whose rows end a short closed loop: each frame with the estimates the controller made on the way.

A history detector (``safety.detector.history``) sees, beside the frame, the controller's last
``k`` estimates and yaw rates. Those exist only along a trajectory, so each row here is the end
of one: a state is drawn as the detector data draws it (``DetectorDataConfig``), the controller
flies it ``k`` control periods under the row's condition with vision in the loop, and the state
it reaches is the row. The row keeps its rendered frame, the tube's label at that state (with the
edge band's own closed loop, as the single-frame data), the ``k`` estimates and yaw rates on the
way, and the controller's estimate on the frame itself. Rows whose aircraft leaves the runway
during those ``k`` periods are dropped (no frame of theirs reaches a detector), and so are the few
turned past the domain's heading (no tube labels them). The splits are
otherwise the single-frame data's (``safety.detector.data``), so ``DetectorData`` reads them and a
single-frame detector trains, calibrates and tests on the very same frames.

On disk: the single-frame layout, plus ``OUT/history.npz`` (``<split>_estimates`` (N, k + 1, 2)
[m, deg], the last on the row's frame; ``<split>_controls`` (N, k) [rad/s]) and ``history`` in
the manifest (steps, controller, dropped rows).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from airsim.datasets import Dataset, render_dataset
from airsim.infra import defaults
from airsim.infra.errors import InputError
from airsim.infra.provenance import read_json
from airsim.loop.dynamics import CONTROL_PERIOD_S
from reachability.tube import Tube
from safety.detector.calib_rows import DrawnRows, rendered_config
from safety.detector.data import (
    SPLITS,
    DetectorData,
    DetectorDataConfig,
    check_coverage,
    label_splits,
    render_calib,
    split_config,
    write_data,
)
from safety.detector.tube_labels import load_tubes

HISTORY_FILE = "history.npz"
MAX_STEPS = 20  # 2 s of control: longer pre-rolls drift the rows far from the drawn distribution


@dataclass(frozen=True)
class History:
    """What the controller did on the way to each row: estimates (N, k + 1, 2) [m, deg], the last on the row's
    frame, and yaw rates (N, k) [rad/s]."""

    estimates: np.ndarray
    controls: np.ndarray

    @property
    def steps(self) -> int:
        return int(self.controls.shape[1])

    def rows(self, idx: np.ndarray) -> History:
        return History(self.estimates[idx], self.controls[idx])


def preroll(
    drawn: DrawnRows,
    controller: str,
    steps: int,
    *,
    resolution: tuple[int, int] = defaults.RESOLUTION,
    workers: int = defaults.WORKERS,
    progress: bool = False,
) -> tuple[DrawnRows, np.ndarray, History]:
    """Every drawn row flown ``steps`` control periods by ``controller`` under its own condition, its camera
    at ``resolution`` (the dataset's: the estimates are of the frames a detector would see).

    Returns the rows at their end states, the mask (N,) of rows still on the runway there, and the
    history on the way (its last estimate NaN: the frame at the end is rendered with the dataset).
    """
    from airsim.loop.jobs import run_conditions

    n = len(drawn)
    ends = np.full((n, 3), np.nan)
    est = np.full((n, steps + 1, 2), np.nan)
    u = np.full((n, steps), np.nan)
    alive = np.zeros(n, bool)
    for ri, r in enumerate(drawn.runways):
        groups = {
            c: sel
            for ci, c in enumerate(drawn.conditions)
            if len(sel := np.flatnonzero((drawn.runway_index == ri) & (drawn.condition_index == ci)))
        }
        if not groups:
            continue
        starts = {c: drawn.state[sel].astype(np.float64) for c, sel in groups.items()}
        trajs = run_conditions(controller, r, starts, horizon=steps * CONTROL_PERIOD_S, workers=workers,
                               resolution=resolution, progress=f"pre-roll {r}" if progress else None)  # fmt: skip
        for c, sel in groups.items():
            tr = trajs[c]
            ends[sel], alive[sel] = tr.states[:, steps], tr.alive[:, steps]
            est[sel, :steps], u[sel] = tr.estimates[:, :steps], tr.controls[:, :steps]
    state = np.where(alive[:, None], ends, drawn.state).astype(np.float32)  # the dropped keep their start
    return replace(drawn, state=state), alive, History(est, u)


def _kept_preroll(
    root: Path, name: str, config: Any, controller: str, steps: int, **run: Any
) -> tuple[DrawnRows, np.ndarray, History]:
    """``preroll`` of split ``name``'s drawn rows, kept in ``root/.preroll_<name>.npz`` under the key of its dataset
    config, the controller's weights and ``steps``: a rerun (a resumed build) does not fly them again."""
    from reachability.policy_blocks import controller_digest

    key = hashlib.sha256(
        f"{config.model_dump_json()}|{controller_digest(controller)}|{steps}".encode()
    ).hexdigest()
    path = root / f".preroll_{name}.npz"
    drawn = DrawnRows.of(config)
    if path.is_file():
        with np.load(path) as z:
            if str(z["key"]) == key:
                return replace(drawn, state=z["state"]), z["alive"], History(z["estimates"], z["controls"])
    ends, alive, hist = preroll(drawn, controller, steps, resolution=config.resolution, **run)
    tmp = path.with_name(f".{path.name}.tmp.npz")
    np.savez(tmp, key=key, state=ends.state, alive=alive, estimates=hist.estimates, controls=hist.controls)
    tmp.replace(path)
    return ends, alive, hist


def _rows(drawn: DrawnRows, keep: np.ndarray) -> DrawnRows:
    return DrawnRows(
        drawn.runways,
        drawn.conditions,
        drawn.state[keep],
        drawn.runway_index[keep],
        drawn.condition_index[keep],
    )


def _in_domain(rows: DrawnRows, tubes: Mapping[str, tuple[Tube, Path]]) -> np.ndarray:
    """Rows (bool (N,)) whose state lies in the domain of their runway's tube."""
    inside = np.zeros(len(rows), bool)
    for ri, r in enumerate(rows.runways):
        sel = rows.runway_index == ri
        d = tubes[r][0].domain
        x = rows.state[sel].astype(np.float64)
        inside[sel] = ((x >= d.lower) & (x <= d.upper)).all(axis=1)
    return inside


def _estimates_on_frames(ds: Dataset, controller: str, batch: int = 512) -> np.ndarray:
    """The controller's estimates (N, 2) on every frame of ``ds``: the last of each row's history."""
    from airsim.taxinet import load

    ctrl = load(controller)
    parts = [
        np.asarray(ctrl.estimate(ds[np.arange(i, min(i + batch, len(ds)))].images))
        for i in range(0, len(ds), batch)
    ]
    return np.concatenate(parts).astype(np.float64) if parts else np.empty((0, 2))


def build_history_data(
    tube_paths: Sequence[str | Path],
    out: str | Path,
    controller: str | Path,
    config: DetectorDataConfig = DetectorDataConfig(),
    *,
    steps: int = 3,
    workers: int = defaults.WORKERS,
    progress: bool = True,
) -> DetectorData:
    """Draw, pre-roll ``steps`` periods with ``controller`` (the tubes' own), label, render and save the three
    splits into ``out`` (renders resume; a rerun with another config replaces them)."""
    if not 1 <= steps <= MAX_STEPS:
        raise InputError(f"`steps` must be in [1, {MAX_STEPS}] control periods; got {steps}.")
    tubes = load_tubes(tube_paths)
    check_coverage(config, tubes)
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    ctrl = str(controller)
    configs = {name: split_config(config, name, i) for i, name in enumerate(SPLITS)}
    drawn: dict[str, Any] = {}
    histories: dict[str, History] = {}
    dropped: dict[str, int] = {}
    for name in SPLITS:
        ends, alive, hist = _kept_preroll(
            root, name, configs[name], ctrl, steps, workers=workers, progress=progress
        )
        keep = alive & _in_domain(ends, tubes)  # a heading turned past the domain's has no label
        drawn[name], histories[name], dropped[name] = _rows(ends, keep), hist.rows(keep), int((~keep).sum())
    arrays, counts = label_splits(drawn, tubes, config, ctrl, workers=workers, progress=progress)
    render: dict[str, Any] = {"workers": workers, "progress": progress}
    for name in ("train", "test"):
        cfg = rendered_config(
            configs[name], drawn[name], np.ones(len(drawn[name]), bool), root, f"{name}_rows.npy"
        )
        render_dataset(cfg, root / name, overwrite=True, **render)
    keep = render_calib(root, configs["calib"], drawn["calib"], arrays, counts, **render)
    histories["calib"] = histories["calib"].rows(keep)
    saved: dict[str, np.ndarray] = {}
    for name in SPLITS:
        ds = Dataset(root / name)
        est = histories[name].estimates
        est[:, -1] = _estimates_on_frames(ds, ctrl)
        saved[f"{name}_estimates"], saved[f"{name}_controls"] = est, histories[name].controls
        counts[name]["dropped_in_preroll"] = dropped[name]
    tmp = root / f".{HISTORY_FILE}.tmp.npz"
    np.savez(tmp, **saved)  # type: ignore[arg-type]
    tmp.replace(root / HISTORY_FILE)
    info = {"steps": steps, "controller": str(Path(ctrl).resolve())}
    write_data(root, config, tubes, arrays, counts, extra={"history": info})
    return DetectorData(root)


def load_history(data: DetectorData | str | Path, split: str) -> History:
    """The history of every row of ``split`` in history data (``build_history_data``)."""
    d = data if isinstance(data, DetectorData) else DetectorData(data)
    path = d.path / HISTORY_FILE
    if not path.is_file() or "history" not in read_json(d.path / "manifest.json", "detector data manifest"):
        raise InputError(
            f"`data` must be history data (`build_history_data`); {d.path} has no {HISTORY_FILE}."
        )
    if split not in SPLITS:
        raise InputError(f"`split` must be one of {', '.join(SPLITS)}; got {split!r}.")
    with np.load(path) as z:
        return History(z[f"{split}_estimates"], z[f"{split}_controls"])
