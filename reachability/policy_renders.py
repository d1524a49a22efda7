"""The renders of policy samples without a stored dataset: rendered again, batch by batch, when read.

``PolicyRenders(samples)`` reads like ``airsim.datasets.Dataset`` for a sequential reader (``len``,
``state``, ``condition``, ``condition_index``, ``conditions``, ``runways``, ``manifest["digest"]``,
``batches``), so a detector can be scored over the samples' renders that were never kept. Renders
are deterministic (the dataset's own ``render_unit``), so they equal the stored dataset's bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from airsim.datasets import Dataset, DatasetConfig, layout
from airsim.datasets.config import Plan
from airsim.datasets.reader import Batch
from airsim.infra.errors import InputError
from reachability.samples import PolicySamples


class PolicyRenders:
    """The renders of ``samples``' rows, made on demand from their render config (``samples.config["render"]``)."""

    def __init__(self, samples: PolicySamples) -> None:
        if "render" not in samples.config:
            raise InputError(
                "`samples` must keep their renders or the config that renders them (`config['render']`, "
                "which `workbench policy sample` of a saved controller writes); got neither."
            )
        self.config = DatasetConfig.model_validate(samples.config["render"])
        self.plan = Plan(self.config)
        if self.plan.n_rows != len(samples):
            raise InputError(
                f"`samples` must hold one row per render ({self.plan.n_rows}); got {len(samples)}."
            )
        rows = layout.row_values(self.plan)
        self.state, self.condition = rows["state"], rows["condition"]  # (N, 3), (N, k)
        self.runway_index, self.condition_index = rows["runway_index"], rows["condition_index"]  # (N,)
        self.conditions, self.runways = list(self.config.conditions), list(self.config.runways)
        self.manifest: dict[str, Any] = {"digest": self.plan.digest(), "config": samples.config["render"]}

    def __len__(self) -> int:
        return self.plan.n_rows

    def batches(self, batch_size: int = 256) -> Iterator[Batch]:
        """Batches of consecutive rows in row order, each rendered when it is reached (a few units in memory)."""
        from airsim.datasets.writer import render_unit

        if batch_size < 1:
            raise InputError(f"`batch_size` must be >= 1; got {batch_size}.")
        size, n = self.config.unit_size, len(self)
        cached: dict[int, np.ndarray] = {}
        for start in range(0, n, batch_size):
            stop = min(n, start + batch_size)
            for u in range(start // size, (stop - 1) // size + 1):
                if u not in cached:
                    cached[u] = render_unit(self.plan, u)[0]  # (unit rows, H, W, 3)
            for u in [u for u in cached if u < start // size]:
                del cached[u]
            units = sorted(cached)
            frames = np.concatenate([cached[u] for u in units])[
                start - units[0] * size : stop - units[0] * size
            ]
            idx = np.arange(start, stop)
            yield Batch(
                idx,
                frames,
                self.state[idx],
                self.condition[idx],
                self.runway_index[idx],
                self.condition_index[idx],
            )


def policy_images(samples_dir: str | Path) -> Dataset | PolicyRenders:
    """The renders of a policy-samples folder (``OUT/samples``, or ``OUT``): its kept dataset, else rendered on demand."""
    d = Path(samples_dir)
    s = PolicySamples.load(d / "samples" if (d / "samples").is_dir() else d)
    kept = s.config.get("images")
    if s.config.get("images_kept", "all") == "all" and kept and Path(kept).is_dir():
        return Dataset(kept)
    return PolicyRenders(s)
