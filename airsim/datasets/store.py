"""The on-disk layout of a dataset: a zarr group, its manifest, and one done-marker per unit.

```
DIR/zarr.json, images/, state/, condition/, runway_index/, condition_index/   (zarr v3)
DIR/manifest.json      schema, config, code version, seeds, input hashes, and the store's random id
DIR/done/<unit>.json   written atomically after the unit's chunk: its content digests (CRC32C a row,
                       and one of the unit's rows of each other per-row array)
DIR/run.json           timings of the last run that rendered (not part of the dataset's identity)
DIR/writer.lock        the single writer's OS lock (``airsim.datasets.lock``)
```
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import google_crc32c
import numpy as np

from airsim.infra.errors import InputError, MissingInput
from airsim.infra.outputs import artifact_kind
from airsim.infra.provenance import read_json

MANIFEST = "manifest.json"
DONE = "done"


def read_manifest(root: Path) -> dict[str, Any] | None:
    """The dataset's manifest, or None where there is none; a damaged one is an error naming the file."""
    p = Path(root) / MANIFEST
    if not p.is_file():
        return None
    return read_json(p, "dataset manifest")


def load_manifest(root: Path) -> dict[str, Any]:
    """The manifest of the image dataset in ``root``: an error naming what the folder holds otherwise."""
    manifest = read_manifest(root)
    if manifest is None:
        raise MissingInput(f"{root} holds no dataset (no {MANIFEST}).")
    if manifest.get("kind") != "image-dataset":
        found = artifact_kind(root) or "an artifact of another kind"
        raise InputError(f"{root} holds {found}, not an image dataset (`workbench render` writes those).")
    return manifest


def store_id(root: Path) -> str | None:
    """The identity of the store in ``root`` (``""`` for stores made before it existed); None where it is gone."""
    try:
        manifest = read_manifest(root)
    except InputError:  # being replaced, or damaged: not the store a writer started on
        return None
    return None if manifest is None else str(manifest.get("store_id", ""))


# What a dataset folder holds (all of it written by the workbench): what `--overwrite` may remove.
ENTRIES = (
    "zarr.json",
    "images",
    "state",
    "condition",
    "runway_index",
    "condition_index",
    MANIFEST,
    DONE,
    "run.json",
)


def chunk_file(root: Path, index: int) -> Path:
    """The file of unit ``index``'s image chunk (zarr v3's default ``c/`` key encoding)."""
    return Path(root) / "images" / "c" / str(index) / "0" / "0" / "0"


def damaged_on_disk(root: Path, done: dict[int, dict[str, Any]]) -> list[int]:
    """Done units whose chunk file is missing or not the size its marker recorded (a cheap stat each)."""
    bad = []
    for index, rec in done.items():
        f = chunk_file(root, index)
        size = rec.get("chunk_bytes")
        if not f.is_file() or (size is not None and f.stat().st_size != size):
            bad.append(index)
    return sorted(bad)


def unit_hash(images: np.ndarray, state: np.ndarray) -> str:
    """SHA-256 of one unit's rows (images and states): the digest of markers written before 2026-12-18."""
    h = hashlib.sha256()  # fed the arrays' own buffers: the bytes of ``tobytes()``, without its copy
    h.update(np.ascontiguousarray(images).reshape(-1).view(np.uint8).data)
    h.update(np.ascontiguousarray(state, np.float32).reshape(-1).view(np.uint8).data)
    return h.hexdigest()


def unit_crc(images: np.ndarray, state: np.ndarray) -> str:
    """The digest of one unit's rows that markers record: the CRC32C of each image, then of the states (hex).

    CRC32C runs in hardware (google-crc32c, zarr's own checksum library): 0.01 ms a 360 x 200 frame
    against SHA-256's 0.15, CPU the renderers beside the writer need; a checksum a row finds the
    changes a check must catch (bit rot, a truncated or rewritten chunk), and says which row.
    """
    ims = np.ascontiguousarray(images)
    crcs = [google_crc32c.value(im.reshape(-1).view(np.uint8).data) for im in ims]
    crcs.append(google_crc32c.value(np.ascontiguousarray(state, np.float32).reshape(-1).view(np.uint8).data))
    return "".join(f"{c:08x}" for c in crcs)


def rows_crc(values: np.ndarray) -> str:
    """The CRC32C (hex) of one unit's rows of a per-row array, as its marker's ``crc32c_arrays`` records it."""
    return f"{google_crc32c.value(np.ascontiguousarray(values).reshape(-1).view(np.uint8).data):08x}"


DIGESTS = {"crc32c": unit_crc, "sha256": unit_hash}  # a marker's key -> how its digest is computed


def digest_of(rec: dict[str, Any]) -> tuple[str, str] | None:
    """(kind, digest) a marker records (``crc32c``, or ``sha256`` for older markers); None if neither."""
    for kind in DIGESTS:
        if isinstance(rec.get(kind), str):
            return kind, rec[kind]
    return None


def marker(root: Path, index: int) -> Path:
    return Path(root) / DONE / f"{index:08d}.json"


def digests(records: dict[int, dict[str, Any]]) -> dict[int, str]:
    """Unit index -> recorded digest, of markers as ``done_records`` returns them."""
    return {k: d[1] for k, rec in records.items() if (d := digest_of(rec))}


def done_units(root: Path) -> dict[int, str]:
    """Unit index -> recorded digest, for every unit marked done."""
    return digests(done_records(root))


def done_records(root: Path) -> dict[int, dict[str, Any]]:
    """Unit index -> its marker (``crc32c`` or ``sha256``, ``rows``, ``chunk_bytes``), for every unit marked done."""
    d = Path(root) / DONE
    out: dict[int, dict[str, Any]] = {}
    if not d.exists():
        return out
    for p in d.glob("*.json"):
        try:
            rec = json.loads(p.read_text())
            if isinstance(rec, dict) and digest_of(rec):
                out[int(p.stem)] = rec
        except (ValueError, AttributeError, json.JSONDecodeError):
            continue  # an unreadable marker counts as not done
    return out


def sweep_partials(root: Path) -> int:
    """Remove orphan ``*.partial`` chunk files a killed writer left behind; returns how many."""
    n = 0
    for p in Path(root).rglob("*.partial"):
        p.unlink(missing_ok=True)
        n += 1
    for p in (Path(root) / DONE).glob(".*.tmp") if (Path(root) / DONE).exists() else []:
        p.unlink(missing_ok=True)
    return n


def size_on_disk(root: Path) -> int:
    return sum(p.stat().st_size for p in Path(root).rglob("*") if p.is_file())
