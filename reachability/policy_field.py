"""The sampled policy as a field ``u(x, d)`` over the domain, the only thing the solvers need of it.

Grid samples are interpolated multilinearly (``reachability.interp``); scattered samples are
first binned onto a grid: each sample goes to its nearest node, a node's value is the mean of
its samples, and a node without samples takes the value of the nearest node that has some
(distance in node units). Outside the grid ``u`` is clamped to its boundary value, so e.g. a
state past ``py_max`` steers as it would at ``py_max``. The Hamiltonian uses ``u`` only, never
``du/dx``, so a piecewise-linear field is enough.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from airsim.infra.errors import InputError
from reachability.domain import ConditionTable, Domain
from reachability.interp import RegularGrid
from reachability.samples import PolicySamples

DEFAULT_BINS = (31, 11, 31)  # bins (px, py, theta) for scattered samples


class PolicyField:
    """``u(x, d)`` [rad/s] on a regular grid per condition: ``values (C, NX, NY, NT)``, multilinear between nodes."""

    def __init__(
        self, values: torch.Tensor, grid: RegularGrid, domain: Domain, table: ConditionTable
    ) -> None:
        if values.ndim != 4 or values.shape[0] != len(table) or tuple(values.shape[1:]) != grid.shape:
            raise InputError(
                f"`values` must have shape ({len(table)}, {grid.shape}); got {tuple(values.shape)}."
            )
        if not torch.isfinite(values).all():
            raise InputError("`values` must be finite; got NaN or inf in the policy field.")
        self.values = values.to(torch.float64)  # (C, NX, NY, NT)
        self.grid = grid
        self.domain = domain
        self.table = table

    @classmethod
    def from_samples(cls, samples: PolicySamples, bins: Sequence[int] | None = None) -> PolicyField:
        """The field of grid samples (their own grid), or of scattered samples binned onto ``bins`` nodes."""
        d = samples.domain
        if samples.grid_shape is not None and bins is None:
            grid = RegularGrid(d.lower, d.upper, samples.grid_shape)
            values = torch.from_numpy(samples.grid_u().astype(np.float64))
            return cls(values, grid, d, samples.table)
        grid = RegularGrid(d.lower, d.upper, tuple(bins or DEFAULT_BINS))
        return cls(_bin(samples, grid), grid, d, samples.table)

    def to(self, device: str | torch.device) -> PolicyField:
        """The same field with its values on ``device``."""
        out = PolicyField.__new__(PolicyField)
        out.values, out.grid, out.domain, out.table = (
            self.values.to(device),
            self.grid,
            self.domain,
            self.table,
        )
        return out

    def __call__(self, states: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """u (...) [rad/s] at states (..., 3) (px m, py m, theta deg) of condition indices ``cond`` (...)."""
        return self.grid.interpolate(self.values, states, cond)

    def numpy(self, states: np.ndarray, cond: int | np.ndarray) -> np.ndarray:
        """u (N,) [rad/s] at states (N, 3) as numpy, for one condition index or one per state."""
        x = torch.as_tensor(np.asarray(states, np.float64)).to(self.values.device)
        c = torch.as_tensor(np.broadcast_to(np.asarray(cond), (len(x),)).copy()).to(self.values.device)
        return self(x, c).cpu().numpy()


def _bin(samples: PolicySamples, grid: RegularGrid) -> torch.Tensor:
    """Mean u per nearest node (C, NX, NY, NT); empty nodes take their nearest filled node's value."""
    shape = grid.shape
    n_nodes = int(np.prod(shape))
    h = np.array([s if s > 0 else 1.0 for s in grid.spacing])
    idx = np.rint((samples.states.astype(np.float64) - np.array(grid.lower)) / h)  # (N, 3) node units
    idx = np.clip(idx, 0, np.array(shape) - 1).astype(np.int64)
    flat = np.ravel_multi_index(tuple(idx.T), shape)  # (N,)
    c = len(samples.condition_names)
    key = samples.condition_index.astype(np.int64) * n_nodes + flat  # (N,)
    total = np.bincount(key, weights=samples.u.astype(np.float64), minlength=c * n_nodes)
    count = np.bincount(key, minlength=c * n_nodes)
    values = np.divide(total, count, out=np.zeros_like(total), where=count > 0).reshape(c, n_nodes)
    filled = (count > 0).reshape(c, n_nodes)
    coords = torch.from_numpy(
        np.stack(np.unravel_index(np.arange(n_nodes), shape), axis=1).astype(np.float64)
    )
    for ci in range(c):
        have = np.flatnonzero(filled[ci])
        if not len(have):
            raise InputError(
                f"`samples` must hold at least one sample of every condition; "
                f"{samples.condition_names[ci]!r} has none."
            )
        empty = np.flatnonzero(~filled[ci])
        src = coords[have]  # (F, 3)
        for i in range(0, len(empty), 4096):
            chunk = empty[i : i + 4096]
            dist = torch.cdist(coords[chunk], src)  # (E, F) in node units
            values[ci, chunk] = values[ci, have[dist.argmin(dim=1).numpy()]]
    return torch.from_numpy(values.reshape(c, *shape))
