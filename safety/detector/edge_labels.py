"""Labels near the tube's boundary decided by the closed loop itself, not by the NRT's sign.

An NRT's value ``V`` errs by about a decimetre where it crosses zero (at the quickstart's KMWH tube,
of the calibration states with ``-0.1 <= V < 0``, half hold in their own closed loop, and of
``0 <= V < 0.1`` 7% fail). A few such false failures among the calibration failures are scored safe
by any detector (they are safe), and, alpha being 0.005, they set ``qhat``: the threshold then flags
nearly every frame. Rows with ``|V| < band`` are therefore rolled out from their state, under their
condition, for the tube's horizon, with the controller the tube is of, and labelled by that rollout.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airsim.datasets import Dataset
from airsim.loop.jobs import run_conditions
from airsim.world.runways import runway
from reachability.tube import Tube


@dataclass(frozen=True)
class EdgeLabels:
    """Labels after the rollouts, which rows were rolled out, and how many changed each way."""

    labels: np.ndarray  # (N,) int8
    confirmed: np.ndarray  # (N,) bool: rows whose label is their rollout's
    to_safe: int  # NRT failures whose closed loop holds
    to_failure: int  # NRT-safe rows whose closed loop leaves the runway

    def counts(self) -> dict[str, int]:
        return {
            "rolled_out": int(self.confirmed.sum()),
            "failure_to_safe": self.to_safe,
            "safe_to_failure": self.to_failure,
        }


def on_runway(ds: Dataset) -> np.ndarray:
    """Rows (bool (N,)) on the runway, ``|px| < B`` of each row's runway."""
    half = np.array([runway(r).half_width_m for r in ds.runways])[ds.runway_index]
    return np.abs(ds.state[:, 0].astype(np.float64)) < half  # type: ignore[no-any-return]


def near_boundary(ds: Dataset, values: np.ndarray, band_m: float) -> np.ndarray:
    """On-runway rows (bool (N,)) whose tube value lies within ``band_m`` of zero."""
    return on_runway(ds) & (np.abs(values) < band_m)


def confirm_edge_labels(
    splits: Sequence[tuple[Dataset, np.ndarray, np.ndarray]],
    tubes: Mapping[str, tuple[Tube, Path]],
    band_m: float,
    controller: str | Path,
    *,
    resolution: tuple[int, int],
    workers: int = 0,
    progress: bool = False,
) -> list[EdgeLabels]:
    """Each split's ``labels`` with every row within ``band_m`` of the boundary replaced by its closed loop's
    verdict (rendered at ``resolution``, as the rows' images were), for ``splits`` of ``(dataset, values,
    labels)``: one pool of rollouts per runway for all of them (its start-up and last wave paid once)."""
    nears = [near_boundary(ds, v, band_m) for ds, v, _ in splits]
    outs = [lab.copy() for _, _, lab in splits]
    runways = sorted({r for ds, _, _ in splits for r in ds.runways})
    for r in runways:
        where: dict[str, list[tuple[int, np.ndarray]]] = {}  # condition -> (split, its rows)
        for k, (ds, _, _) in enumerate(splits):
            if r not in ds.runways:
                continue
            ri = ds.runways.index(r)
            for ci, c in enumerate(ds.conditions):
                ix = np.flatnonzero(nears[k] & (ds.runway_index == ri) & (ds.condition_index == ci))
                if len(ix):
                    where.setdefault(c, []).append((k, ix))
        if not where:
            continue
        starts = {
            c: np.concatenate([splits[k][0].state[ix].astype(np.float64) for k, ix in parts])
            for c, parts in where.items()
        }
        trajs = run_conditions(
            str(controller),
            r,
            starts,
            horizon=tubes[r][0].domain.horizon_s,
            workers=workers,
            resolution=resolution,
            progress=f"rollouts near the boundary ({r})" if progress else None,
        )
        for c, parts in where.items():
            failed, at = trajs[c].failed.astype(np.int8), 0
            for k, ix in parts:
                outs[k][ix] = failed[at : at + len(ix)]
                at += len(ix)
    result = []
    for (_, _, labels), near, out in zip(splits, nears, outs, strict=True):
        changed = near & (out != labels)
        result.append(
            EdgeLabels(out, near, int((changed & (labels == 1)).sum()), int((changed & (labels == 0)).sum()))
        )
    return result
