"""The detector's data: rendered images labelled 1 where their state lies in the tube of their condition.

Three splits, each a resumable image dataset (``airsim.datasets``) with its labels beside it:

* ``train``: the runways and conditions the detector learns from;
* ``calib``: fresh states of the same runways and conditions, each state drawn under one
  condition (so its rows are exchangeable, as the conformal guarantee assumes); only its
  on-runway failures are used, so only they are rendered (``safety.detector.calib_rows``): a
  share ``held_out`` of its states is kept out of calibration, and their failures test the
  guarantee (recall at alpha) in distribution; the rest's failures are the failure-only
  calibration set of the conformal threshold;
* ``test``: the held-out time of day on every runway, some never seen in training.

The default split mirrors the paper (train KMWH, KATL, PAEI at morning and night, clear and
overcast; test all five runways at evening) at sizes a 2-core CPU renders and trains in a few
minutes; ``PAPER_SIZES`` are the paper's 240K / 40K / 120K images.

Labels are ``V <= 0`` except within ``confirm_band_m`` of the boundary, where the NRT's error is
as large as ``V`` and each row's own closed loop decides (``safety.detector.edge_labels``).

On disk: ``OUT/<split>/`` (the image dataset), ``OUT/labels.npz`` (``<split>_label`` int8,
``<split>_value`` float32, the tube value ``V`` per row, and ``<split>_confirmed`` bool, the rows
labelled by their rollout; ``calib_drawn_*``: the same for every drawn calib state, rendered or
not), ``OUT/calib_rows.npy`` (the calib rows rendered) and ``OUT/manifest.json`` (config, tube
digests, counts; the calib split's ``drawn_rows`` beside its ``rows``).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
from airsim.infra import defaults
from airsim.infra.errors import InputError, MissingInput
from airsim.infra.outputs import CARD
from airsim.infra.provenance import code_version, read_json, write_json_atomic
from reachability.tube import WEIGHTS, Tube
from safety.detector.calib_rows import DrawnRows, rendered_config
from safety.detector.edge_labels import confirm_edge_labels, on_runway
from safety.detector.network import INPUT_SIZE, detector_inputs
from safety.detector.tube_labels import check_answers, label_rows, load_tubes

SCHEMA = "fd-data/1"
SPLITS = ("train", "calib", "test")
TRAIN_RUNWAYS = ("KMWH", "KATL", "PAEI")
ALL_RUNWAYS = ("KMWH", "KATL", "PAEI", "KEWR", "KSFO")
TRAIN_CONDITIONS = ("morning-clear", "morning-overcast", "night-clear", "night-overcast")
TEST_CONDITIONS = ("evening-clear", "evening-overcast")


class SplitSpec(BaseModel):
    """One split: runways x conditions, ``n`` uniform states per runway (every condition renders them; in
    ``calib``, each condition its own ``n``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    runways: tuple[str, ...] = Field(min_length=1)
    conditions: tuple[str, ...] = Field(min_length=1)
    n: int = Field(ge=1, description="states per runway")


class DetectorDataConfig(BaseModel):
    """The three splits, the image size and the seed (split ``i`` samples its states with ``seed + i``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    train: SplitSpec = SplitSpec(runways=TRAIN_RUNWAYS, conditions=TRAIN_CONDITIONS, n=700)
    calib: SplitSpec = SplitSpec(runways=TRAIN_RUNWAYS, conditions=TRAIN_CONDITIONS, n=250)
    test: SplitSpec = SplitSpec(runways=ALL_RUNWAYS, conditions=TEST_CONDITIONS, n=300)
    resolution: tuple[int, int] = defaults.RESOLUTION
    states: Literal["runway", "domain"] = Field(
        "runway",
        description="where states are drawn: on the runway |px| < B (the frames a rollout sees), or the "
        "whole domain |px| <= X (a third already off the runway: reported apart)",
    )
    store_size: tuple[int, int] | None = Field(
        None, description="(width, height) frames are area-resized to on disk (None: as rendered)"
    )
    held_out: float = Field(
        0.25,
        ge=0,
        lt=1,
        description="share of the calib split's states kept out of calibration: their failures test the guarantee",
    )
    confirm_band_m: float = Field(
        0.1,
        ge=0,
        le=1,
        description="rows whose tube value |V| [m] is below this are labelled by their own closed loop (the "
        "controller rolled out from the row's state), not by the NRT's sign; 0: the NRT alone, as the paper",
    )
    seed: int = Field(0, ge=0)

    def split(self, name: str) -> SplitSpec:
        if name not in SPLITS:
            raise InputError(f"`split` must be one of {', '.join(SPLITS)}; got {name!r}.")
        return getattr(self, name)  # type: ignore[no-any-return]


# the paper's sizes: 240K training, 40K calibration (failures only there), 120K test images;
# stored at 180 x 100 (twice the detector's input: 400K full frames would take ~90 GB raw)
PAPER_SIZES = DetectorDataConfig(
    train=SplitSpec(runways=TRAIN_RUNWAYS, conditions=TRAIN_CONDITIONS, n=20_000),
    calib=SplitSpec(runways=TRAIN_RUNWAYS, conditions=TRAIN_CONDITIONS, n=3_400),
    test=SplitSpec(runways=ALL_RUNWAYS, conditions=TEST_CONDITIONS, n=12_000),
    store_size=(180, 100),
)


def tube_digest(directory: str | Path) -> str:
    """Content hash of a tube (its weights and card)."""
    h = hashlib.sha256()
    for name in (WEIGHTS, CARD):
        h.update((Path(directory) / name).read_bytes())
    return h.hexdigest()[:16]


def check_coverage(config: DetectorDataConfig, tubes: Mapping[str, tuple[Tube, Path]]) -> None:
    """Raise a one-line error if a split needs a runway or condition no tube has."""
    for name in SPLITS:  # missing tubes first: the commonest mistake
        for r in config.split(name).runways:
            if r not in tubes:
                raise InputError(
                    f"split `{name}` needs a tube of runway {r}; the tubes given cover {', '.join(tubes) or 'none'}."
                )
    for name in SPLITS:
        sp = config.split(name)
        for r in sp.runways:
            for c in sp.conditions:
                check_answers(tubes[r][0], name, r, c)


def label_splits(
    datasets: dict[str, Dataset],
    tubes: Mapping[str, tuple[Tube, Path]],
    config: DetectorDataConfig,
    controller: str | Path | None,
    *,
    workers: int,
    progress: bool,
) -> tuple[dict[str, np.ndarray], dict[str, dict[str, int]]]:
    """Every split's tube values and labels (``<split>_value``, ``_label``, ``_confirmed``) and its counts;
    the rows near the boundary of all splits rolled out together."""
    arrays: dict[str, np.ndarray] = {}
    edge: dict[str, dict[str, int]] = {name: {} for name in datasets}
    labelled = {name: label_rows(ds, tubes) for name, ds in datasets.items()}
    if config.confirm_band_m > 0:
        confirmed = confirm_edge_labels(
            [(datasets[n], *labelled[n]) for n in datasets],
            tubes,
            config.confirm_band_m,
            controller,  # type: ignore[arg-type]  # checked by build_detector_data
            resolution=config.resolution,
            workers=workers,
            progress=progress,
        )
        for name, conf in zip(datasets, confirmed, strict=True):
            labelled[name] = (labelled[name][0], conf.labels)
            arrays[f"{name}_confirmed"], edge[name] = conf.confirmed, conf.counts()
    counts = {}
    for name, ds in datasets.items():
        values, labels = labelled[name]
        arrays[f"{name}_value"], arrays[f"{name}_label"] = values, labels
        on = Split(name, ds, labels, values).on_runway
        counts[name] = {
            "rows": len(labels),
            "failures": int(labels.sum()),
            "on_runway_rows": int(on.sum()),
            "on_runway_failures": int(labels[on].sum()),
            **edge[name],
        }
    return arrays, counts


def build_detector_data(
    tube_paths: Sequence[str | Path],
    out: str | Path,
    config: DetectorDataConfig = DetectorDataConfig(),
    *,
    workers: int = defaults.WORKERS,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
    controller: str | Path | None = None,
) -> DetectorData:
    """Render the three splits into ``out`` (resuming what is there) and label them from the tubes.

    ``overwrite`` replaces a split that holds another config's renders (else that is an error).
    ``controller`` (the one the tubes are of) rolls out the rows within ``config.confirm_band_m`` of
    the tube's boundary (``safety.detector.edge_labels``); it is needed unless the band is 0.
    """
    tubes = load_tubes(tube_paths)
    check_coverage(config, tubes)
    if config.confirm_band_m > 0 and controller is None:
        raise InputError(
            f"`confirm_band_m` = {config.confirm_band_m} needs the controller the tubes are of (to roll out "
            "the rows near the boundary); pass `controller`, or set `confirm_band_m` to 0 for the NRT's labels."
        )
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    configs = {name: split_config(config, name, i) for i, name in enumerate(SPLITS)}
    datasets: dict[str, Any] = {}
    for name in ("train", "test"):
        render_dataset(configs[name], root / name, workers=workers, executor=executor, address=address,
                       progress=progress, overwrite=overwrite)  # fmt: skip
        datasets[name] = Dataset(root / name)
    datasets["calib"] = DrawnRows.of(configs["calib"])  # labelled first: only its failures are rendered
    arrays, counts = label_splits(datasets, tubes, config, controller, workers=workers, progress=progress)
    render_calib(root, configs["calib"], datasets["calib"], arrays, counts, workers=workers, executor=executor,
                 address=address, progress=progress)  # fmt: skip
    write_data(root, config, tubes, arrays, counts)
    return DetectorData(root)


def render_calib(
    root: Path,
    config: DatasetConfig,
    drawn: DrawnRows,
    arrays: dict[str, np.ndarray],
    counts: dict[str, dict[str, int]],
    **render: Any,
) -> np.ndarray:
    """Render the calib split's on-runway failures alone into ``root/calib`` and cut its arrays and counts to
    them in place (the drawn rows' kept as ``calib_drawn_*``); returns the kept rows' mask over the drawn."""
    keep = (arrays["calib_label"] == 1) & on_runway(drawn)  # type: ignore[arg-type]  # it reads what both have
    if not keep.any():
        raise InputError(
            f"the calib split's {len(keep)} states hold no on-runway failure to calibrate on; raise its `n`."
        )
    # the failures' renders follow from the config and the tubes: a rerun with other tubes replaces them
    render_dataset(rendered_config(config, drawn, keep, root), root / "calib", overwrite=True, **render)
    for k in ("value", "label", "confirmed"):
        if f"calib_{k}" in arrays:
            arrays[f"calib_drawn_{k}"], arrays[f"calib_{k}"] = (
                arrays[f"calib_{k}"],
                arrays[f"calib_{k}"][keep],
            )
    counts["calib"]["drawn_rows"], counts["calib"]["rows"] = counts["calib"]["rows"], int(keep.sum())
    return keep


def write_data(
    root: Path,
    config: DetectorDataConfig,
    tubes: Mapping[str, tuple[Tube, Path]],
    arrays: dict[str, np.ndarray],
    counts: dict[str, dict[str, int]],
    extra: Mapping[str, Any] | None = None,
) -> None:
    """``labels.npz`` and then ``manifest.json`` (``extra`` keys added to it), each written whole."""
    tmp = root / ".labels.npz.tmp.npz"
    np.savez(tmp, **arrays)  # type: ignore[arg-type]
    tmp.replace(root / "labels.npz")
    write_json_atomic(
        root / "manifest.json",
        {
            "schema": SCHEMA,
            "config": config.model_dump(mode="json"),
            "tubes": {r: {"path": str(p.resolve()), "digest": tube_digest(p)} for r, (_, p) in tubes.items()},
            "counts": counts,
            "code_version": code_version(),
            **(extra or {}),
        },
    )


def split_config(config: DetectorDataConfig, name: str, i: int) -> DatasetConfig:
    """The image dataset of split ``name`` (the ``i``-th): uniform states, per condition in ``calib``."""
    sp = config.split(name)
    return DatasetConfig(
        runways=sp.runways,
        conditions=sp.conditions,
        # calib: every state drawn once (under one condition), so calibration rows are exchangeable
        states=StatesSpec(mode="uniform", n=sp.n, px_extent=config.states, per_condition=name == "calib"),
        resolution=config.resolution,
        store_size=config.store_size,
        seed=config.seed + i,
    )


@dataclass
class Split:
    """One split: its image dataset, labels (N,) int8 (1 = leads to failure) and tube values (N,)."""

    name: str
    dataset: Dataset
    labels: np.ndarray
    values: np.ndarray

    @property
    def on_runway(self) -> np.ndarray:
        """Rows (bool (N,)) on the runway, ``|px| < B``: the only frames a rollout shows (it stops at failure)."""
        return on_runway(self.dataset)

    def failures(self, on_runway: bool = True) -> np.ndarray:
        """Rows labelled as failures (on the runway only, by default; ``DetectorData.calibration_rows`` cuts the calib
        split's into the calibration set and the held-out test)."""
        mask = self.labels == 1
        return np.flatnonzero(mask & self.on_runway if on_runway else mask)

    def groups(self, on_runway: bool = True) -> list[tuple[str, str, np.ndarray]]:
        """``(runway, condition, rows)`` for each runway x condition of the split (on-runway rows by default)."""
        ds = self.dataset
        keep = self.on_runway if on_runway else np.ones(len(ds), bool)
        out = []
        for ri, r in enumerate(ds.runways):
            for ci, c in enumerate(ds.conditions):
                rows = np.flatnonzero((ds.runway_index == ri) & (ds.condition_index == ci) & keep)
                if len(rows):
                    out.append((r, c, rows))
        return out


class DetectorData:
    """A failure-detector dataset written by ``build_detector_data``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        man = self.path / "manifest.json"
        if not man.is_file():
            raise MissingInput(
                f"{self.path} holds no failure-detector data (no manifest.json); run `workbench detector dataset`."
            )
        self.manifest: dict[str, Any] = read_json(man, "failure-detector data manifest")
        if self.manifest.get("schema") != SCHEMA:
            raise InputError(f"`schema` of {man} must be {SCHEMA!r}; got {self.manifest.get('schema')!r}.")
        with np.load(self.path / "labels.npz") as z:
            self._arrays = {k: z[k] for k in z.files}

    @property
    def digest(self) -> str:
        """Hash of the labels and of the manifest's config and tubes."""
        h = hashlib.sha256(
            json.dumps([self.manifest["config"], self.manifest["tubes"]], sort_keys=True).encode()
        )
        for k in sorted(self._arrays):
            h.update(self._arrays[k].tobytes())
        return h.hexdigest()[:16]

    def split(self, name: str) -> Split:
        if name not in SPLITS:
            raise InputError(f"`split` must be one of {', '.join(SPLITS)}; got {name!r}.")
        return Split(
            name, Dataset(self.path / name), self._arrays[f"{name}_label"], self._arrays[f"{name}_value"]
        )

    def calibration_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The calib split's on-runway failures cut by state: (calibration rows, held-out rows), ``held_out``
        of the states (data written before the field existed: none) kept out of calibration."""
        cfg = self.manifest["config"]
        return held_out_split(self.split("calib"), float(cfg.get("held_out", 0.0)), int(cfg.get("seed", 0)))


def held_out_split(split: Split, share: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``split``'s on-runway failures (rows) cut into calibration and held-out ones, disjoint in states:
    a random ``share`` of the distinct (runway, state) pairs, and every row of them, is held out."""
    if not 0.0 <= share < 1.0:
        raise InputError(f"`held_out` must be in [0, 1); got {share}.")
    ds = split.dataset
    key = np.column_stack([ds.runway_index.astype(np.float64), ds.state.astype(np.float64)])  # (N, 4)
    _, state_id = np.unique(key, axis=0, return_inverse=True)
    state_id = state_id.ravel()
    n_states = int(state_id.max()) + 1 if len(state_id) else 0
    held_states = np.random.default_rng(seed).permutation(n_states)[: round(share * n_states)]
    held = np.isin(state_id, held_states)  # (N,)
    rows = split.failures()
    return rows[~held[rows]], rows[held[rows]]


def dataset_inputs(
    ds: Dataset, rows: np.ndarray | None = None, batch: int = 512, size: tuple[int, int] | None = None
) -> np.ndarray:
    """Detector inputs (N, 3, h, w) uint8 of a dataset's rows at ``size`` (default the detector's 90 x 50),
    computed batch by batch into one array (no second copy: 240K inputs are 3.2 GB)."""
    w, h = size or INPUT_SIZE
    rows = np.arange(len(ds)) if rows is None else np.asarray(rows)
    out = np.empty((len(rows), 3, h, w), np.uint8)
    for i in range(0, len(rows), batch):
        out[i : i + batch] = detector_inputs(ds[rows[i : i + batch]].images, (w, h))
    return out


def score_rows(fn: Any, ds: Any, rows: np.ndarray, batch: int = 512) -> np.ndarray:
    """``fn(images)`` over a dataset's rows, batch by batch (the images never all sit in memory)."""
    parts = [np.asarray(fn(ds[rows[i : i + batch]].images), np.float64) for i in range(0, len(rows), batch)]
    return np.concatenate(parts) if parts else np.empty(0)
