"""Whether a dataset is whole: every unit present and decodable with its recorded hash (``check``), and
un-marking the damaged units so the same render command renders exactly those again (``repair``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import zarr

from airsim.datasets import store
from airsim.datasets.config import DatasetConfig, Plan


def check(root: str | Path) -> list[str]:
    """Every unit present and readable with its recorded hash, counts right; returns the problems found."""
    return [text for _, text in _problems(Path(root))]


def _problems(root: Path) -> list[tuple[int | None, str]]:
    """(unit index or None for the whole dataset, problem) for everything ``check`` reports."""
    manifest = store.read_manifest(root)
    if manifest is None:
        return [(None, f"{root} holds no dataset (no {store.MANIFEST})")]
    plan = Plan(DatasetConfig.model_validate(manifest["config"]))
    problems: list[tuple[int | None, str]] = []
    if plan.digest() != manifest["digest"]:
        problems.append(
            (None, "manifest digest does not match its config (edited by hand, or written by other code)")
        )
    done = store.done_records(root)
    group = zarr.open_group(str(root), mode="r")
    images, state = store.array(group, "images"), store.array(group, "state")
    if images.shape[0] != plan.n_rows or state.shape[0] != plan.n_rows:
        problems.append((None, f"row count {images.shape[0]} != {plan.n_rows} planned"))
    for u in plan.units:
        where = f"unit {u.index} (rows {u.start}-{u.stop})"
        if u.index not in done:
            problems.append((u.index, f"{where} missing"))
            continue
        kind, want = store.digest_of(done[u.index]) or ("crc32c", "")
        try:
            got = store.DIGESTS[kind](
                np.asarray(images[u.start : u.stop]), np.asarray(state[u.start : u.stop])
            )
        except Exception as err:  # a truncated or corrupted chunk fails to decode
            problems.append((u.index, f"{where} unreadable: {type(err).__name__}: {err}"))
            continue
        if got != want:
            problems.append((u.index, f"{where} {_mismatch(kind, got, want, u.start)}"))
    extra = sorted(set(done) - {u.index for u in plan.units})
    if extra:
        problems.append((None, f"markers for units that do not exist: {json.dumps(extra)}"))
    return problems


def _mismatch(kind: str, got: str, want: str, start: int) -> str:
    """What a digest mismatch says: the changed rows where the digest has one checksum a row."""
    if kind != "crc32c" or len(got) != len(want):
        return f"{kind} mismatch: its chunk changed after it was written"
    n = len(got) // 8 - 1  # image rows; the last checksum is the states'
    rows = [start + i for i in range(n) if got[8 * i : 8 * i + 8] != want[8 * i : 8 * i + 8]]
    parts = [f"rows {', '.join(map(str, rows[:5]))}{' ...' if len(rows) > 5 else ''}"] if rows else []
    parts += ["the states"] if got[-8:] != want[-8:] else []
    return f"crc32c mismatch: {' and '.join(parts) or 'its chunk'} changed after it was written"


def repair(root: str | Path) -> list[int]:
    """Un-mark every unit that ``check`` finds missing, unreadable or changed; returns their indices.

    The next run of the same render command renders exactly those units again.
    """
    root = Path(root)
    bad = sorted(index for index, _ in _problems(root) if index is not None)
    for index in bad:
        store.marker(root, index).unlink(missing_ok=True)
    return bad
