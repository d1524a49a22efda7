"""The zarr layout of a dataset, all of it derived from its plan: the group and its arrays' metadata,
and the per-row arrays (``state``, ``condition``, ``runway_index``, ``condition_index``).

``create`` writes it when a store is made; only the images are rendered later, unit by unit.
Whatever is derived from the plan can be written again exactly, so ``restore_metadata`` rewrites
a group or array ``zarr.json`` that is missing, unreadable or of the wrong shape, and
``restore_rows`` rewrites the chunks of the per-row arrays that no longer hold the plan's
values; both leave the image chunks, and anything else in the folder, as they are.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec

from airsim.datasets.config import Plan
from airsim.infra.errors import InputError
from airsim.world.conditions import PARAMETERS

IMAGES = "images"
ROW_ARRAYS = ("state", "condition", "runway_index", "condition_index")
ARRAYS = (IMAGES, *ROW_ARRAYS)
ROW_CHUNK = 1 << 16  # rows per chunk of the per-row arrays (written once, by the driver)
GROUP = "zarr.json"
GROUP_ATTRS = ("runways", "conditions", "condition_parameters", "condition_table")

# blosc lz4 on bit-planes: 2-3x faster to write than zstd level 1 and smaller by day (the sensor's noise
# lives in the low bits; the high bit-planes compress); level 1 encodes a 360 x 200 frame in 0.2 ms by
# day against level 5's 0.3, to the same size (1.59x against 1.60x); `tools/bench/datasets.py`
# measures the rate
IMAGE_CODEC = BloscCodec(cname="lz4", clevel=1, shuffle="bitshuffle", typesize=1)


def meta_file(name: str) -> str:
    """The metadata file of array ``name`` (or of the group, for ``""``), relative to the store."""
    return f"{name}/zarr.json" if name else GROUP


def row_values(plan: Plan, start: int = 0, stop: int | None = None) -> dict[str, np.ndarray]:
    """The per-row arrays' values of rows [start, stop) (default: all), in their stored dtypes."""
    stop = plan.n_rows if stop is None else stop
    rw, cond, st = plan.rows(start, stop)
    states = plan.row_states(rw, st)
    table = plan.condition_table()
    params = np.array([table[c] for c in plan.config.conditions], np.float32).reshape(-1, len(PARAMETERS))
    return {
        "state": states,  # (rows, 3) px [m], py [m], theta [deg]
        "condition": params[cond],  # (rows, k)
        "runway_index": rw.astype(np.int16),  # (rows,)
        "condition_index": cond.astype(np.int16),  # (rows,)
    }


def _shapes(plan: Plan) -> dict[str, tuple[tuple[int, ...], tuple[int, ...], str]]:
    """Array name -> (shape, chunk shape, dtype) as the plan gives them."""
    w, h = plan.config.stored_size
    n, k, rows = plan.n_rows, len(PARAMETERS), min(plan.n_rows, ROW_CHUNK)
    return {
        IMAGES: ((n, h, w, 3), (plan.config.unit_size, h, w, 3), "uint8"),
        "state": ((n, 3), (rows, 3), "float32"),
        "condition": ((n, k), (rows, k), "float32"),
        "runway_index": ((n,), (rows,), "int16"),
        "condition_index": ((n,), (rows,), "int16"),
    }


def _declare(root: Path, plan: Plan) -> Any:
    """Write the group's and every array's metadata into ``root`` (no chunks); returns the group."""
    group = zarr.open_group(str(root), mode="a")  # never mode "w": it empties the whole folder
    for name, (shape, chunks, dtype) in _shapes(plan).items():
        compressors: Any = [IMAGE_CODEC] if name == IMAGES else "auto"  # zarr's default: zstd
        group.create_array(name, shape=shape, chunks=chunks, dtype=dtype, compressors=compressors)
    group.attrs.update(
        {
            "runways": [s.name for s in plan.specs],
            "conditions": list(plan.config.conditions),
            "condition_parameters": list(PARAMETERS),
            "condition_table": plan.condition_table(),
        }
    )
    return group


def create(root: Path, plan: Plan) -> None:
    """Write a new store's layout: the metadata, and every row of the per-row arrays."""
    group = _declare(root, plan)
    for name, values in row_values(plan).items():
        group[name][:] = values


def metadata_damage(root: Path, plan: Plan) -> dict[str, str]:
    """Metadata file (``zarr.json``, ``images/zarr.json``, ...) -> what is wrong with it, for each damaged one.

    Missing, not JSON, not the node it should be, or (arrays) a shape, chunk shape or dtype other
    than the plan's. A codec is not compared: stores of older versions hold other codecs.
    """
    damage: dict[str, str] = {}
    wanted: dict[str, Any] = {"": None, **_shapes(plan)}
    for name, want in wanted.items():
        rel = meta_file(name)
        p = Path(root) / rel
        if not p.is_file():
            damage[rel] = "missing"
            continue
        try:
            meta = json.loads(p.read_bytes())
        except (json.JSONDecodeError, UnicodeDecodeError):
            damage[rel] = "not valid JSON"
            continue
        if not isinstance(meta, dict) or meta.get("node_type") != ("array" if name else "group"):
            damage[rel] = f"not the metadata of a zarr {'array' if name else 'group'}"
        elif not name:
            attrs = meta.get("attributes")
            if not isinstance(attrs, dict) or any(k not in attrs for k in GROUP_ATTRS):
                damage[rel] = f"missing the attributes {', '.join(GROUP_ATTRS)}"
        else:
            shape, chunks, dtype = want
            grid = (meta.get("chunk_grid") or {}).get("configuration", {}).get("chunk_shape")
            got = (meta.get("shape"), grid, meta.get("data_type"))
            if got != (list(shape), list(chunks), dtype):
                damage[rel] = (
                    f"shape, chunks, dtype {got} where the config gives {(list(shape), list(chunks), dtype)}"
                )
    return damage


def restore_metadata(root: Path, plan: Plan, files: list[str]) -> list[str]:
    """Write the metadata ``files`` (as ``metadata_damage`` names them) again from the plan; returns them."""
    with tempfile.TemporaryDirectory(prefix="workbench-layout-") as scratch:
        _declare(Path(scratch), plan)
        for rel in files:
            target = Path(root) / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
            tmp.write_bytes((Path(scratch) / rel).read_bytes())
            os.replace(tmp, target)
    return list(files)


def read_rows(arr: Any) -> tuple[np.ndarray, np.ndarray]:
    """All rows of a per-row array, and a mask of the rows whose chunk decodes (rows of others are zero)."""
    try:
        return np.asarray(arr[:]), np.ones(arr.shape[0], bool)
    except Exception:  # a damaged chunk fails to decode (zarr's and the codecs' errors vary): chunk by chunk
        values = np.zeros(arr.shape, arr.dtype)
        ok = np.ones(arr.shape[0], bool)
        step = int(arr.chunks[0])
        for c0 in range(0, arr.shape[0], step):
            try:
                values[c0 : c0 + step] = arr[c0 : c0 + step]
            except Exception:  # this chunk is the damaged one
                ok[c0 : c0 + step] = False
        return values, ok


def restore_rows(root: Path, plan: Plan) -> list[str]:
    """Rewrite every chunk of the per-row arrays that does not decode to the plan's values; says which."""
    group = zarr.open_group(str(root), mode="r+")
    want = row_values(plan)
    restored = []
    for name in ROW_ARRAYS:
        arr: Any = group[name]
        values, ok = read_rows(arr)
        step = int(arr.chunks[0])
        for c0 in range(0, plan.n_rows, step):
            c1 = min(c0 + step, plan.n_rows)
            if not ok[c0:c1].all() or not np.array_equal(values[c0:c1], want[name][c0:c1]):
                arr[c0:c1] = want[name][c0:c1]
                restored.append(f"{name} rows {c0}-{c1}")
    return restored


def open_arrays(root: Path) -> tuple[Any, dict[str, Any]]:
    """The store's group and its arrays; a missing or unreadable one is an ``InputError`` naming the fix."""
    fix = f"run `workbench dataset check {root} --repair`, then the same render command again."
    try:
        group = zarr.open_group(str(root), mode="r")
    except Exception as err:  # zarr raises its own not-found and JSON errors
        raise InputError(
            f"dataset {root} is damaged: its {GROUP} cannot be read ({type(err).__name__}); {fix}"
        ) from None
    arrays = {}
    for name in ARRAYS:
        try:
            arr = group[name]
        except Exception as err:  # a missing or unreadable zarr.json: KeyError, or zarr's own errors
            raise InputError(
                f"dataset {root} is damaged: {meta_file(name)} is missing or unreadable ({type(err).__name__}); {fix}"
            ) from None
        if not hasattr(arr, "shape"):
            raise InputError(f"dataset {root} is damaged: {name!r} must be an array; got a group; {fix}")
        arrays[name] = arr
    return group, arrays
