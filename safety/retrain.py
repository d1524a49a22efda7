"""Incremental retraining (paper §VI): failures mined from a tube, rendered, added to the training set.

One iteration draws initially safe states ``|px| < B`` uniformly and keeps those in the
controller's tube (``V <= 0``: they leave the runway within ``T``), renders each condition's
states as an image dataset, labels them with the true state (targets ``(px, theta)``), repeats
them so they make up ``share`` of the new training set, and fine-tunes the parent's weights on
it with the parent's recipe (architecture, epochs, batch size, learning rate), as the paper
does; ``fine_tune=False`` trains from fresh weights instead. The validation split is drawn over
source frames, so an upsampled image's copies all sit on one side of it; the fine-tuning's seed
(split, batch order) comes from ``(seed, k)``, as the mined sample does::

    m = round(share / (1 - share) * n_original)      # mined rows, so m / (n_original + m) ~ share

``n_original`` is the parent's whole training set: its original rows and the mined rows of
earlier iterations, so iterations accumulate failures. The card records each iteration's
mined datasets (paths, digests, share, seed), and from these the set is rebuilt. Iteration
``k`` mines the stream ``(seed, k)``, so it finds fresh failures even in the same tube. By default
the mined images go to ``OUT.mined/<condition>/``, with the states in ``OUT.mined/<condition>.npy``,
beside the new model ``OUT``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from airsim.datasets import Dataset
from airsim.infra import defaults, model_files
from airsim.infra.errors import InputError
from airsim.taxinet import TaxiNetwork, load, save
from airsim.taxinet.storage import SCHEMA
from airsim.taxinet.training import TrainConfig, split_indices, train
from airsim.taxinet.training_set import (
    Part,
    part_errors,
    part_features,
    part_groups,
    retraining_rows,
    round_parts,
    training_parts,
)
from airsim.world.runways import runway as runway_spec
from reachability.domain import Domain
from reachability.tube import Tube
from safety.detector.data import tube_digest
from safety.mining import check_condition, mine_failure_states, render_mined

PAPER_CONDITIONS = defaults.CONDITIONS  # the paper mines KMWH at morning and night, clear


def _stem(out: str | Path) -> Path:
    """``out`` without a ``.pt``/``.json`` suffix: a model's weights and card share this stem."""
    p = Path(out)
    return p.with_suffix("") if p.suffix in (".pt", ".json") else p


def fine_tuning_seed(seed: int, iteration: int) -> int:
    """The fine-tuning's seed (validation split, batch order) of retraining ``seed``'s ``iteration``.

    Drawn from the stream ``(seed, iteration)``, as the mined sample is, so every seed varies both.
    """
    return int(np.random.SeedSequence([seed, iteration]).generate_state(1)[0])


def _mining_ranges(states: Mapping[str, Any], dom: Domain) -> tuple[list[float], list[float]]:
    """(py, theta) ranges to mine: the training data's within the tube's domain, where the controller learnt.

    A tube's py range reaches past the data's, to hold the trajectories; the controller never saw states there.
    """
    py = [max(states["py_range_m"][0], dom.py_range_m[0]), min(states["py_range_m"][1], dom.py_range_m[1])]
    th = [
        max(states["theta_range_deg"][0], dom.theta_range_deg[0]),
        min(states["theta_range_deg"][1], dom.theta_range_deg[1]),
    ]
    return py, th


def _check_tube_and_conditions(t: Tube, runways: Sequence[str], conditions: Sequence[str]) -> None:
    """Fail early unless the tube is on a training runway and ``conditions`` are distinct and minable in it."""
    trained_on = [runway_spec(r).name for r in runways]
    if t.domain.runway not in trained_on:
        raise InputError(
            f"`tube` must be on a runway the controller was trained on ({', '.join(trained_on)}); "
            f"got a tube of {t.domain.runway}."
        )
    if not conditions or len(set(conditions)) != len(conditions):
        raise InputError(f"`conditions` must name distinct conditions; got {list(conditions)}.")
    for c in conditions:
        check_condition(t, c)


def _mined_root(out: str | Path, mined_dir: str | Path | None) -> Path:
    """Folder of the mined images: ``mined_dir``, by default ``OUT.mined/`` beside the new model."""
    return Path(mined_dir) if mined_dir is not None else _stem(out).with_name(_stem(out).name + ".mined")


def _earlier_rounds(parent: Mapping[str, Any]) -> list[Any]:
    """The parent's retraining rounds, oldest first, its own last: the history the new card carries on."""
    if "retraining" not in parent:
        return []
    return [
        *parent["retraining"]["earlier"],
        {k: v for k, v in parent["retraining"].items() if k != "earlier"},
    ]


def _round_record(
    *,
    controller: str | Path,
    parent: Mapping[str, Any],
    tube: str | Path,
    t: Tube,
    iteration: int,
    conditions: Sequence[str],
    n: int,
    share: float,
    seed: int,
    py: list[float],
    th: list[float],
    mined: dict[str, Any],
    n_before: int,
    m: int,
) -> dict[str, Any]:
    """The card's record of this round (parent, tube, mining box, mined datasets, rows): the set is rebuilt from it."""
    return {
        "iteration": iteration,
        "parent": {
            "path": str(Path(controller).resolve()),
            "weights_sha256": parent["weights_sha256"],
            "iteration": iteration - 1,
        },
        "tube": {
            "path": str(Path(tube).resolve()),
            "digest": tube_digest(tube),
            "runway": t.domain.runway,
            "policy": t.card.get("training", {}).get("policy"),
        },
        "conditions": list(conditions),
        "n_per_condition": n,
        "share": share,
        "seed": seed,
        "mining_box": {"px_abs_below_m": t.domain.half_width_m, "py_range_m": py, "theta_range_deg": th},
        "mined": mined,
        "rows": {"original": n_before, "mined": m, "total": n_before + m, "mined_share": m / (n_before + m)},
    }


def _train_with_card(
    parts: list[Part],
    cfg: TrainConfig,
    parent: Mapping[str, Any],
    rnd: dict[str, Any],
    earlier: list[Any],
    progress: bool,
    init: TaxiNetwork | None = None,
) -> tuple[TaxiNetwork, dict[str, Any]]:
    """Train on ``parts`` with ``cfg`` (from ``init``'s weights if given); the model and its card."""
    x, y = part_features(parts, cfg.arch)
    groups = part_groups(parts)  # (N,) source frames: upsampled copies stay on one side of the split
    threads = 1 if cfg.arch == "tiny" else None
    model, metrics = train(x, y, **asdict(cfg), threads=threads, init=init, groups=groups, progress=progress)
    val, _ = split_indices(len(x), cfg.val_fraction, cfg.seed, groups)
    with torch.inference_mode():
        pred = model(torch.from_numpy(x[val])).double().numpy()  # (Nval, 2)
    card = {
        "recipe": {**parent["recipe"], "train": asdict(cfg)},
        "training_data": parent["training_data"],
        "iteration": rnd["iteration"],
        "retraining": {**rnd, "earlier": earlier},
        "metrics": {k: v for k, v in metrics.items() if k != "config"},
        "val_per_condition": part_errors(parts, val, pred),
    }
    return model, card


def _mine_and_render(
    t: Tube,
    conditions: Sequence[str],
    n: int,
    stream: tuple[int, int],
    ranges: tuple[list[float], list[float]],
    root: Path,
    size: tuple[int, int],
    workers: int,
    overwrite: bool,
    progress: bool,
) -> dict[str, Path]:
    """``n`` failure states per condition mined from ``t`` (``stream`` = (seed, iteration): each iteration mines a
    fresh stream, even from the same tube) in the parent's ``ranges`` (py, theta), rendered under ``root``."""
    py, th = ranges
    states = mine_failure_states(t, conditions, n, stream, py_range_m=py, theta_range_deg=th)
    return render_mined(states, t.domain.runway, root, size, workers, overwrite=overwrite, progress=progress)


def _mined_record(paths: Mapping[str, Path]) -> dict[str, dict[str, Any]]:
    """Per condition, the mined renders' folder, digest and count, as the round record keeps them."""
    sets = {c: Dataset(p) for c, p in paths.items()}
    return {
        c: {"path": str(p), "digest": sets[c].manifest["digest"], "n": len(sets[c])} for c, p in paths.items()
    }


def retrain(
    controller: str | Path,
    tube: str | Path,
    out: str | Path,
    *,
    conditions: Sequence[str] = PAPER_CONDITIONS,
    n: int = 1000,
    share: float = 0.3,
    seed: int = 0,
    resolution: tuple[int, int] | None = None,
    workers: int = defaults.WORKERS,
    epochs: int | None = None,
    mined_dir: str | Path | None = None,
    fine_tune: bool = True,
    overwrite: bool = False,
    progress: bool = True,
) -> tuple[Path, dict[str, Any]]:
    """One iteration of incremental training: mine ``n`` failures per condition, retrain; ``(path, card)``.

    ``controller`` was trained by ``train_from_dataset`` or ``retrain``; ``tube`` is its tube on one of
    its training runways. Mined images go to ``mined_dir`` (default ``OUT.mined/``), rendered at
    ``resolution`` (default the training data's); ``epochs`` overrides the recipe's; ``fine_tune``
    starts from the parent's weights (the paper), else from fresh ones. ``overwrite`` replaces mined
    renders of other states and a controller already at ``out``.
    """
    if _stem(out).resolve() == _stem(controller).resolve():
        raise InputError(f"`out` must differ from the controller retrained; got {out} for both.")
    model_files.claim_pair(out, overwrite=overwrite, option="out", schema=SCHEMA)  # before any work
    parent_ctrl = load(controller)  # checks the weights against the card
    parent = parent_ctrl.card
    parts = training_parts(parent)
    retraining_rows(sum(len(p.rows) for p in parts), 1, share)  # a bad share fails before anything runs
    t = Tube.load(tube)
    data_cfg = parent["recipe"]["data"]
    _check_tube_and_conditions(t, data_cfg["runways"], conditions)
    iteration = int(parent.get("iteration", 0)) + 1
    changes = {
        "seed": fine_tuning_seed(seed, iteration),
        **({"epochs": epochs} if epochs is not None else {}),
    }
    cfg = TrainConfig(**{**parent["recipe"]["train"], **changes})

    py, th = _mining_ranges(data_cfg["states"], t.domain)
    w, h = resolution or data_cfg["resolution"]
    where, size = _mined_root(out, mined_dir), (int(w), int(h))
    paths = _mine_and_render(
        t, conditions, n, (seed, iteration), (py, th), where, size, workers, overwrite, progress
    )

    n_before = sum(len(p.rows) for p in parts)
    earlier = _earlier_rounds(parent)
    mined = _mined_record(paths)
    m = len(retraining_rows(n_before, sum(v["n"] for v in mined.values()), share, seed))
    rnd = _round_record(
        controller=controller,
        parent=parent,
        tube=tube,
        t=t,
        iteration=iteration,
        conditions=conditions,
        n=n,
        share=share,
        seed=seed,
        py=py,
        th=th,
        mined=mined,
        n_before=n_before,
        m=m,
    )
    parts += round_parts(rnd, n_before)
    rnd["fine_tuned"] = fine_tune

    init = parent_ctrl.model.cpu() if fine_tune else None
    model, card = _train_with_card(parts, cfg, parent, rnd, earlier, progress, init)
    path = save(model, out, card=card, overwrite=overwrite)
    return path, json.loads(path.with_suffix(".json").read_text())  # as written, with the weights' hash
