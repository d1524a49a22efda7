"""The calibration split drawn, labelled, and rendered only where it is used: its on-runway failures.

Conformal calibration of a recall guarantee reads the failures alone (the held-out quarter's
failures test it); the safe frames, ~95% of the split, were rendered and never read. So the
split's states are drawn as before (``StatesSpec.per_condition``: every state under one
condition, exchangeable rows), labelled by the tubes (and, near the boundary, by their own
closed loop) before anything renders, and only the on-runway failures are rendered, as a
``rows`` dataset (``airsim.datasets``). The labels of the drawn rows are kept beside it
(``calib_drawn_*`` in labels.npz), so the counts say what was drawn and what was rendered.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airsim.datasets import DatasetConfig, StatesSpec
from airsim.datasets.config import Plan

ROWS_FILE = "calib_rows.npy"  # beside the split's folder: (N, 5) runway, condition, px, py, theta


@dataclass(frozen=True)
class DrawnRows:
    """A split's rows before rendering: what labelling reads of a dataset (its states, runways and conditions)."""

    runways: list[str]
    conditions: list[str]
    state: np.ndarray  # (N, 3) float32
    runway_index: np.ndarray  # (N,) int16
    condition_index: np.ndarray  # (N,) int16

    def __len__(self) -> int:
        return len(self.state)

    @classmethod
    def of(cls, config: DatasetConfig) -> DrawnRows:
        """Every row the dataset ``config`` would render, in its order (nothing rendered)."""
        plan = Plan(config)
        rw, cond, st = plan.rows(0, plan.n_rows)
        return cls(
            list(config.runways),
            list(config.conditions),
            plan.row_states(rw, st),
            rw.astype(np.int16),
            cond.astype(np.int16),
        )


def rendered_config(
    config: DatasetConfig, drawn: DrawnRows, keep: np.ndarray, folder: Path, file_name: str = ROWS_FILE
) -> DatasetConfig:
    """The dataset of the ``keep`` rows of ``drawn`` alone: their rows file ``file_name`` written into ``folder``,
    and its config."""
    table = np.column_stack(
        [drawn.runway_index[keep], drawn.condition_index[keep], drawn.state[keep].astype(np.float64)]
    ).astype(np.float64)
    path = folder / file_name
    tmp = folder / f".{file_name}.tmp.npy"
    np.save(tmp, table)
    tmp.replace(path)
    return config.model_copy(update={"states": StatesSpec(mode="rows", file=str(path.resolve()))})
