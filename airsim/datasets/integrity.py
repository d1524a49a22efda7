"""Whether a dataset is whole (``check``), and making it whole again (``repair``).

Whole: the group's and every array's metadata readable and as the config gives it, every unit
marked done, and every array's rows of each unit (images, states, conditions, indices) with the
digests its marker recorded. Repair writes again what derives from the config (the metadata,
the per-row arrays: exactly, from the plan), then un-marks the units whose images are still
missing, unreadable or changed, so the same render command renders exactly those again.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from airsim.datasets import layout, store
from airsim.datasets.config import DatasetConfig, Plan
from airsim.datasets.lock import writer_lock

Problem = tuple[int | None, str]  # (the unit's index, or None for the whole dataset; what is wrong)


def check(root: str | Path) -> list[str]:
    """Every unit present and readable with its recorded digests, the layout as configured; the problems found."""
    return [text for _, text in _problems(Path(root))]


def _problems(root: Path) -> list[Problem]:
    """(unit index or None for the whole dataset, problem) for everything ``check`` reports."""
    if store.read_manifest(root) is None:
        return [(None, f"{root} holds no dataset (no {store.MANIFEST})")]
    manifest = store.load_manifest(root)  # a folder of another kind: one line naming it
    plan = Plan(DatasetConfig.model_validate(manifest["config"]))
    problems: list[Problem] = []
    if plan.digest() != manifest["digest"]:
        problems.append(
            (None, "manifest digest does not match its config (edited by hand, or written by other code)")
        )
    damage = layout.metadata_damage(root, plan)
    problems += [
        (None, f"{rel} is {why}: `--repair` writes it again from the config") for rel, why in damage.items()
    ]
    if layout.meta_file("") in damage:
        return problems
    group = zarr.open_group(str(root), mode="r")
    readable = [n for n in layout.ARRAYS if layout.meta_file(n) not in damage]
    rows = {n: layout.read_rows(group[n]) for n in readable if n != layout.IMAGES}
    images = group[layout.IMAGES] if layout.IMAGES in readable else None
    done = store.done_records(root)
    want = layout.row_values(plan)
    for u in plan.units:
        if u.index not in done:
            problems.append((u.index, f"unit {u.index} (rows {u.start}-{u.stop}) missing"))
            continue
        problems += [(u.index, p) for p in _unit(u, done[u.index], images, rows, want)]
    extra = sorted(set(done) - {u.index for u in plan.units})
    if extra:
        problems.append((None, f"markers for units that do not exist: {json.dumps(extra)}"))
    return problems


def _unit(
    u: Any, rec: dict[str, Any], images: Any, rows: dict[str, Any], want: dict[str, np.ndarray]
) -> list[str]:
    """What is wrong with done unit ``u``: its images against its marker, each per-row array's rows against theirs."""
    where = f"unit {u.index} (rows {u.start}-{u.stop})"
    kind, digest = store.digest_of(rec) or ("crc32c", "")
    states = want["state"][u.start : u.stop]  # the plan's: the images are checked apart from the state rows
    out = []
    if images is not None:
        try:
            got = store.DIGESTS[kind](np.asarray(images[u.start : u.stop]), states)
        except Exception as err:  # a truncated or corrupted chunk fails to decode
            out.append(f"{where} unreadable: {type(err).__name__}: {err}")
        else:
            if kind == "crc32c" and len(got) == len(digest):
                got, digest = got[:-8], digest[:-8]  # the images' checksums; the states' follows below
            if got != digest:
                out.append(f"{where} {_mismatch(kind, got, digest, u.start)}")
    recorded = dict(rec.get("crc32c_arrays") or {})
    if kind == "crc32c" and len(rec["crc32c"]) >= 8:
        recorded["state"] = rec["crc32c"][-8:]
    for name, (values, ok) in rows.items():
        if not ok[u.start : u.stop].all():
            out.append(f"{where} {name} unreadable: its chunk does not decode")
            continue
        expected = recorded.get(name) or store.rows_crc(want[name][u.start : u.stop])
        if store.rows_crc(values[u.start : u.stop].astype(want[name].dtype)) != expected:
            out.append(f"{where} {name} crc32c mismatch: its rows changed after they were written")
    return out


def _mismatch(kind: str, got: str, want: str, start: int) -> str:
    """What an images digest mismatch says: the changed rows where the digest has one checksum a row."""
    if kind != "crc32c" or len(got) != len(want):
        return f"{kind} mismatch: its chunk changed after it was written"
    rows = [start + i for i in range(len(got) // 8) if got[8 * i : 8 * i + 8] != want[8 * i : 8 * i + 8]]
    return f"crc32c mismatch: rows {', '.join(map(str, rows[:5]))}{' ...' if len(rows) > 5 else ''} changed after it was written"


def restore(root: Path, plan: Plan) -> list[str]:
    """Write again, exactly, what derives from the config: damaged metadata, per-row chunks off the plan.

    Returns what was written (``images/zarr.json``, ``state rows 0-48``, ...); image chunks are left
    as they are. The caller holds the writer lock.
    """
    damage = layout.metadata_damage(root, plan)
    restored = layout.restore_metadata(root, plan, list(damage)) if damage else []
    return restored + layout.restore_rows(root, plan)


def damaged_units(root: Path) -> list[int]:
    """The units ``check`` finds missing, unreadable or changed."""
    return sorted({index for index, _ in _problems(root) if index is not None})


@dataclass(frozen=True)
class Repair:
    """What ``repair`` did: the files and rows it wrote again from the config, and the units it un-marked."""

    restored: list[str]
    unmarked: list[int]


def repair(root: str | Path) -> Repair:
    """Restore what derives from the config, then un-mark every unit still damaged (under the writer lock).

    The next run of the same render command renders exactly the un-marked units again.
    """
    root = Path(root)
    manifest = store.load_manifest(root)
    with writer_lock(root, option="PATH"):
        restored = restore(root, Plan(DatasetConfig.model_validate(manifest["config"])))
        bad = damaged_units(root)
        for index in bad:
            store.marker(root, index).unlink(missing_ok=True)
    return Repair(restored, bad)
