"""Reading a rendered dataset without loading it: random access and batched iteration.

``Dataset(path)[i]`` reads the rows it names (whole chunks are decoded, only the asked rows
kept); ``batches`` walks chunks in order (or shuffled chunk groups) so memory stays bounded
by a few chunks whatever the dataset's size. A ``transform`` (e.g. TaxiNet preprocessing)
is applied to each batch of images on the fly.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from airsim.datasets import layout, store
from airsim.infra.errors import InputError

SLICE_CHUNKS = 8  # chunks per slice read: 512 frames, ~110 MB at 360 x 200, bound the memory of a sparse read


@dataclass
class Batch:
    """Rows of a dataset: images (B, H, W, 3) uint8 (or the transform's output), states, conditions."""

    index: np.ndarray  # (B,) row numbers
    images: np.ndarray
    state: np.ndarray  # (B, 3) px [m], py [m], theta [deg]
    condition: np.ndarray  # (B, k) condition parameters
    runway_index: np.ndarray  # (B,)
    condition_index: np.ndarray  # (B,)

    def __len__(self) -> int:
        return len(self.index)


class Dataset:
    """A rendered image dataset on disk (see ``airsim.datasets.store`` for the layout)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.manifest = store.load_manifest(self.path)  # another kind of folder: one line naming it
        self.group, arrays = layout.open_arrays(self.path)  # a damaged layout: one line naming the fix
        self.images: Any = arrays[layout.IMAGES]
        # the small per-row arrays are read once (12 bytes a row for the states)
        self.state, self.condition, self.runway_index, self.condition_index = (
            self._row_array(arrays[name], name) for name in layout.ROW_ARRAYS
        )
        attrs: dict[str, Any] = dict(self.group.attrs)
        missing = [k for k in layout.GROUP_ATTRS if k not in attrs]
        if missing:
            raise InputError(
                f"dataset {self.path} is damaged: its zarr.json lacks {', '.join(missing)}; run "
                f"`workbench dataset check {self.path} --repair`, then the same render command again."
            )
        self.runways: list[str] = list(attrs["runways"])
        self.conditions: list[str] = list(attrs["conditions"])
        self.condition_parameters: list[str] = list(attrs["condition_parameters"])
        self.chunk_rows = int(self.images.chunks[0])

    def _row_array(self, arr: Any, name: str) -> np.ndarray:
        """All rows of a per-row array; a chunk that fails to decode is an error naming the fix."""
        values, ok = layout.read_rows(arr)
        if not ok.all():
            raise InputError(
                f"dataset {self.path}: its {name} array cannot be read (the chunk from row {int(np.argmin(ok))} "
                "does not decode); "
                f"run `workbench dataset check {self.path} --repair`, then the same render command again."
            )
        return values

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @property
    def complete(self) -> bool:
        return len(store.done_units(self.path)) == int(self.manifest["units"])

    def _rows(self, idx: np.ndarray, transform: Callable[[np.ndarray], Any] | None) -> Batch:
        order = np.argsort(idx, kind="stable")
        sorted_idx = idx[order]
        imgs = self._read(sorted_idx) if len(idx) else np.empty((0, *self.images.shape[1:]), np.uint8)
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        imgs = imgs[inv]
        return Batch(
            idx,
            transform(imgs) if transform else imgs,
            self.state[idx],
            self.condition[idx],
            self.runway_index[idx],
            self.condition_index[idx],
        )

    def _read(self, sorted_idx: np.ndarray) -> np.ndarray:
        """Images of sorted rows; a chunk that fails to decode names its unit and the command that finds all."""
        try:
            return self._read_slices(sorted_idx)
        except Exception as err:  # zstd or zarr fail on a truncated or corrupted chunk file
            units = sorted({int(i) // self.chunk_rows for i in sorted_idx})
            bad = next((u for u in units if not _decodes(self.images, u, self.chunk_rows)), units[0])
            raise InputError(
                f"dataset {self.path}: unit {bad} (rows {bad * self.chunk_rows}-"
                f"{min((bad + 1) * self.chunk_rows, len(self))}) cannot be read ({type(err).__name__}); run "
                f"`workbench dataset check {self.path} --repair`, then the same render command again."
            ) from None

    def _read_slices(self, rows: np.ndarray) -> np.ndarray:
        """Images of sorted rows, each run of up to ``SLICE_CHUNKS`` consecutive chunks read as one slice.

        zarr reads a slice several times faster than the same rows through its orthogonal index
        (0.6 against 3.7 ms a 360 x 200 frame); a chunk is decoded whole either way.
        """
        chunk = rows // self.chunk_rows
        cut = np.flatnonzero((np.diff(chunk) > 1) | (np.diff(chunk // SLICE_CHUNKS) != 0)) + 1
        parts = []
        for seg in np.split(rows, cut):
            lo = int(seg[0])
            parts.append(np.asarray(self.images[lo : int(seg[-1]) + 1])[seg - lo])
        return np.concatenate(parts)

    def __getitem__(self, key: int | slice | np.ndarray | list[int]) -> Batch:
        """Rows by index, slice or index array (any order; repeated rows allowed)."""
        n = len(self)
        if isinstance(key, slice):
            idx = np.arange(n)[key]
        else:
            idx = np.atleast_1d(np.asarray(key, np.int64))
            if idx.size and (idx.min() < -n or idx.max() >= n):
                raise IndexError(f"row index must be in [-{n}, {n}); got {idx.min()}..{idx.max()}.")
            idx = idx % n
        return self._rows(idx, None)

    def batches(
        self,
        batch_size: int = 256,
        *,
        shuffle: bool = False,
        seed: int = 0,
        transform: Callable[[np.ndarray], Any] | None = None,
        rows: np.ndarray | None = None,
        chunks_per_group: int = 8,
    ) -> Iterator[Batch]:
        """Batches over ``rows`` (default: all). Shuffled: chunk groups in random order, rows shuffled within."""
        if batch_size < 1:
            raise InputError(f"`batch_size` must be >= 1; got {batch_size}.")
        rows = np.arange(len(self)) if rows is None else np.asarray(rows, np.int64)
        chunk_of = rows // self.chunk_rows
        chunks = np.unique(chunk_of)
        rng = np.random.default_rng(seed)
        if shuffle:
            chunks = rng.permutation(chunks)
        buffer: list[np.ndarray] = []
        for g in range(0, len(chunks), chunks_per_group):
            group_rows = rows[np.isin(chunk_of, chunks[g : g + chunks_per_group])]
            if shuffle:
                group_rows = rng.permutation(group_rows)
            buffer.append(group_rows)
            pending = np.concatenate(buffer)
            while len(pending) >= batch_size:
                yield self._rows(pending[:batch_size], transform)
                pending = pending[batch_size:]
            buffer = [pending]
        rest = np.concatenate(buffer) if buffer else np.empty(0, np.int64)
        if len(rest):
            yield self._rows(rest, transform)


def _decodes(images: Any, unit: int, rows: int) -> bool:
    """Whether the chunk of ``unit`` decodes."""
    try:
        images[unit * rows : (unit + 1) * rows]
    except Exception:  # the damaged chunk
        return False
    return True
