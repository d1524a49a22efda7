"""The on-disk layout of a dataset: a zarr group, its manifest, and one done-marker per unit.

```
DIR/zarr.json, images/, state/, condition/, runway_index/, condition_index/   (zarr v3)
DIR/manifest.json      schema, config, code version, seeds, input hashes (deterministic)
DIR/done/<unit>.json   written atomically after the unit's chunk: its content hash
DIR/run.json           timings of the last run (not part of the dataset's identity)
```
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from airsim.paths import REPO_ROOT

MANIFEST = "manifest.json"
DONE = "done"


def code_version() -> str:
    """Package version and git commit (with '+dirty' for local changes) of the code that wrote a dataset."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("runway-workbench")
    except PackageNotFoundError:
        v = "unknown"
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=5
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha = ""
    return f"{v}+{sha}" if sha else v


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to a temporary file and rename it: a killed writer leaves the old file or none."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True))
    os.replace(tmp, path)


def read_manifest(root: Path) -> dict[str, Any] | None:
    p = Path(root) / MANIFEST
    if not p.exists():
        return None
    return json.loads(p.read_text())  # type: ignore[no-any-return]


def unit_hash(images: np.ndarray, state: np.ndarray) -> str:
    """Content hash of one unit's rows (images and states)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(images).tobytes())
    h.update(np.ascontiguousarray(state, np.float32).tobytes())
    return h.hexdigest()


def marker(root: Path, index: int) -> Path:
    return Path(root) / DONE / f"{index:08d}.json"


def done_units(root: Path) -> dict[int, str]:
    """Unit index -> recorded hash, for every unit marked done."""
    d = Path(root) / DONE
    out: dict[int, str] = {}
    if not d.exists():
        return out
    for p in d.glob("*.json"):
        try:
            out[int(p.stem)] = json.loads(p.read_text())["sha256"]
        except (ValueError, KeyError, json.JSONDecodeError):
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


def array(group: Any, name: str) -> Any:
    """A zarr array of a group (typed ``Any``: zarr's stubs return Array | Group)."""
    arr = group[name]
    if not hasattr(arr, "shape"):
        raise ValueError(f"dataset entry {name!r} must be an array; got a group.")
    return arr


def size_on_disk(root: Path) -> int:
    return sum(p.stat().st_size for p in Path(root).rglob("*") if p.is_file())
