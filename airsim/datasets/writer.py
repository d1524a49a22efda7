"""``render_dataset``: render a dataset unit by unit into zarr, resumably, on a local pool or Ray.

Each unit (one zarr chunk of rows) is rendered by a worker that keeps one sensor per runway
for the whole run, written as whole chunks (zarr writes a chunk to ``.partial`` and renames
it), then recorded as done by an atomic marker holding its content digest (a CRC32C a row). A killed run
leaves only finished units and orphan ``.partial`` files, which the next run sweeps; it
then renders exactly the missing units, so the final store equals an uninterrupted run's.
"""

from __future__ import annotations

import logging
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import zarr
from zarr.codecs import BloscCodec

from airsim.datasets import store
from airsim.datasets.config import SCHEMA_VERSION, DatasetConfig, Plan
from airsim.environment import PARAMETERS
from airsim.errors import InputError, MissingInput
from airsim.outputs import claim_output, remove_written
from airsim.provenance import code_version, write_json_atomic

log = logging.getLogger(__name__)


class DatasetMismatch(InputError):
    """The output folder holds another dataset (or other files)."""


@dataclass(frozen=True)
class RenderSummary:
    """What a render did."""

    path: Path
    rows: int
    rendered: int  # rows rendered by this run
    units_done_before: int
    seconds: float
    size_bytes: int

    @property
    def rate(self) -> float:
        return self.rendered / self.seconds if self.seconds > 0 else 0.0


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def _differences(old: dict[str, Any], new: dict[str, Any]) -> str:
    a, b = _flat(old), _flat(new)
    diffs = [f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    return "; ".join(diffs[:4]) + (" ..." if len(diffs) > 4 else "")


# blosc lz4 on bit-planes: 2-3x faster to write than zstd level 1 and smaller by day (the sensor's noise
# lives in the low bits; the high bit-planes compress); level 1 encodes a 360 x 200 frame in 0.2 ms by
# day against level 5's 0.3, to the same size (1.59x against 1.60x); `tools/bench/datasets.py`
# measures the rate
IMAGE_CODEC = BloscCodec(cname="lz4", clevel=1, shuffle="bitshuffle", typesize=1)
# every unit's chunk is written, even an all-black one (its marker records the chunk file), and
# zarr's scan for chunks equal to the fill value, ~1 ms a 360 x 200 frame, is skipped
WRITE_CONFIG: Any = {"write_empty_chunks": True}


def _create(root: Path, plan: Plan) -> None:
    cfg = plan.config
    w, h = cfg.stored_size
    n, size = plan.n_rows, cfg.unit_size
    group = zarr.open_group(str(root), mode="a")  # never mode "w": it empties the whole folder
    group.create_array(
        "images", shape=(n, h, w, 3), chunks=(size, h, w, 3), dtype="uint8", compressors=[IMAGE_CODEC]
    )
    rw, cond, st = plan.rows(0, n)
    states = np.stack(plan.states)[rw, st]  # (n, 3)
    table = plan.condition_table()
    params = np.array([table[c] for c in cfg.conditions], np.float32)[cond]  # (n, k)
    for name, arr in (
        ("state", states.astype(np.float32)),
        ("condition", params),
        ("runway_index", rw.astype(np.int16)),
        ("condition_index", cond.astype(np.int16)),
    ):
        a = group.create_array(
            name, shape=arr.shape, chunks=(min(n, 1 << 16), *arr.shape[1:]), dtype=arr.dtype
        )
        a[:] = arr
    group.attrs.update(
        {
            "runways": [s.name for s in plan.specs],
            "conditions": list(cfg.conditions),
            "condition_parameters": list(PARAMETERS),
            "condition_table": table,
        }
    )
    manifest = {
        "kind": "image-dataset",
        "schema_version": SCHEMA_VERSION,
        "digest": plan.digest(),
        "identity": plan.identity(),
        "config": plan.config.model_dump(mode="json"),
        "seeds": {"states": cfg.seed},
        "code_version": code_version(),
        "rows": n,
        "units": len(plan.units),
    }
    (root / store.DONE).mkdir(parents=True, exist_ok=True)
    write_json_atomic(root / store.MANIFEST, manifest)


# A file inside a dataset's folders that the workbench wrote: a zarr array's metadata and chunks (and
# zarr's writes in progress), a done-marker (and ours in progress). Anything else is a user's.
_OWN_FILE = re.compile(
    r"[a-z_]+/(?:zarr\.json|c(?:/\d+)+|(?:zarr|c(?:/\d+)+)\.[0-9a-f]+\.partial)"
    r"|done/(?:\d+\.json|\.\d+\.json\.\d+\.tmp)"
)


def _replace(out: Path) -> None:
    """Remove the dataset in ``out``: only the files a dataset writes, never a user's beside or inside them."""
    remove_written(out, store.ENTRIES, lambda rel: _OWN_FILE.fullmatch(rel) is not None)
    for pattern in (".fault-*", "*.partial", ".*.tmp"):  # test faults, writes a kill left behind
        for p in out.glob(pattern):
            p.unlink()


def prepare(config: DatasetConfig, out: Path, overwrite: bool = False) -> tuple[Plan, dict[int, str]]:
    """Validate ``out`` against ``config``: create the store, or return the units already done.

    ``out`` must be new, empty or a dataset (``claim_output``); ``overwrite`` replaces only a
    dataset of another config. Done units whose chunk file is missing or has changed size are
    un-marked here, so the run renders them again.
    """
    plan = Plan(config)
    plan.warn_outside_domain()
    # a store killed while it was created (zarr's own .partial files, our .tmp ones) is created again
    out = claim_output(out, "image-dataset", allowed=(*store.ENTRIES, "*.partial", ".*.tmp"))
    manifest = store.read_manifest(out)
    if manifest is not None and manifest.get("digest") != plan.digest():
        if not overwrite:
            raise DatasetMismatch(
                f"{out} holds a different dataset ({_differences(manifest.get('identity', {}), plan.identity())}); "
                "use --overwrite to replace it."
            )
        manifest = None  # replaced below
    if manifest is None:
        out.mkdir(parents=True, exist_ok=True)
        _replace(out)  # an old dataset, or what a killed creation left (claim_output: only dataset entries)
        _create(out, plan)
        return plan, {}
    swept = store.sweep_partials(out)
    if swept:
        log.info("swept %d orphan .partial chunk files", swept)
    records = store.done_records(out)
    for index in store.damaged_on_disk(out, records):
        log.warning("unit %d's chunk is missing or damaged; rendering it again", index)
        store.marker(out, index).unlink(missing_ok=True)
        del records[index]
    return plan, store.digests(records)


# --- the worker side ---------------------------------------------------------------------------
UNITS_PER_JOB = 4  # units handed to a worker at once (pipelined: render one while the last is written)
_WORKER: dict[Any, Any] = {}  # per worker process: the open store, the plan, one sensor per runway


def _worker_plan(root: str) -> tuple[Plan, Any]:
    cached = _WORKER.get("root")
    if cached != root:
        manifest = store.read_manifest(Path(root))
        assert manifest is not None, root
        _WORKER.update(
            root=root,
            plan=Plan(DatasetConfig.model_validate(manifest["config"])),
            images=zarr.open_array(str(Path(root) / "images"), mode="r+").with_config(WRITE_CONFIG),
        )
    return _WORKER["plan"], _WORKER["images"]


def _sensor(spec: Any, config: DatasetConfig) -> Any:
    from airsim.sensor import Sensor

    camera = config.camera()
    key = ("sensor", spec.name, spec.digest(), camera, config.seed)
    if key not in _WORKER:
        _WORKER[key] = Sensor(spec, camera=camera, seed=config.seed)
    return _WORKER[key]


def _maybe_fault(root: str, index: int) -> None:
    """Testing aid: ``WORKBENCH_KILL_UNIT=k[:times]`` makes the worker on unit k die (``times`` times, default 1)."""
    spec = os.environ.get("WORKBENCH_KILL_UNIT")
    if not spec:
        return
    unit, _, times = spec.partition(":")
    if int(unit) != index:
        return
    counter = Path(root) / f".fault-{index}"
    seen = int(counter.read_text()) if counter.exists() else 0
    if seen < int(times or 1):
        counter.write_text(str(seen + 1))
        os._exit(17)


def render_unit(plan: Plan, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Images (rows, H, W, 3) and states (rows, 3) of unit ``index``, on this process's sensors (nothing written)."""
    unit = plan.units[index]
    cfg = plan.config
    rw, cond, st = plan.rows(unit.start, unit.stop)
    w, h = cfg.stored_size
    out = np.empty((unit.stop - unit.start, h, w, 3), np.uint8)
    states = np.stack(plan.states)[rw, st]  # (rows, 3)
    for r in np.unique(rw):
        sensor = _sensor(plan.specs[r], cfg)
        for c in np.unique(cond[rw == r]):
            sel = np.nonzero((rw == r) & (cond == c))[0]
            frames = sensor.render_batch(states[sel], cfg.conditions[c])
            if cfg.store_size is not None:  # area resize, as a detector's input stage does
                frames = np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in frames])
            out[sel] = frames
    return out, states


def _write_unit(
    root: str, images: Any, plan: Plan, index: int, pixels: np.ndarray, states: np.ndarray
) -> None:
    """Write a unit's chunk, then (only then) its done-marker with the content hash."""
    unit = plan.units[index]
    images[unit.start : unit.stop] = pixels
    digest = store.unit_crc(pixels, states)
    size = store.chunk_file(Path(root), index).stat().st_size
    write_json_atomic(
        store.marker(Path(root), index),
        {"crc32c": digest, "rows": [unit.start, unit.stop], "chunk_bytes": size},
    )


def render_job(item: tuple[int, str, tuple[int, ...]]) -> int:
    """Render and write the units of a job; returns how many rows it wrote.

    Each unit's chunk is compressed and written on a background thread while the next unit
    renders (compression costs about as much as rendering); a unit's marker is written only
    after its chunk, so a killed job leaves complete units or none.
    """
    from concurrent.futures import ThreadPoolExecutor

    _, root, indices = item
    plan, images = _worker_plan(root)
    done = store.done_units(Path(root))
    rows = 0
    with ThreadPoolExecutor(max_workers=1) as writer:
        pending = None
        for index in indices:
            if index in done:  # a retried job: keep what the last attempt finished
                continue
            _maybe_fault(root, index)
            pixels, states = render_unit(plan, index)
            if pending is not None:
                pending.result()
            pending = writer.submit(_write_unit, root, images, plan, index, pixels, states)
            rows += len(pixels)
        if pending is not None:
            pending.result()
    return rows


# --- the driver side ---------------------------------------------------------------------------
def render_dataset(
    config: DatasetConfig,
    out: str | Path,
    *,
    workers: int = 1,
    executor: str = "local",
    address: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> RenderSummary:
    """Render ``config`` into ``out`` (resuming whatever is already there); returns a summary."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from airsim.executors import WorkerDied, WorkerDiedOn, make_executor

    root = Path(out)
    # everything that can refuse comes first: the executor (and a Ray cluster's connection), the
    # states, the output folder; only then may `overwrite` replace an old dataset
    ex = make_executor(executor, workers=workers, address=address)
    ex.connect()
    plan, done = prepare(config, root, overwrite=overwrite)
    todo = [u for u in plan.units if u.index not in done]
    t0 = time.perf_counter()
    rendered = 0
    if todo:
        per_job = max(1, min(UNITS_PER_JOB, len(todo) // max(1, 2 * workers)))
        jobs = [
            (todo[i].index, str(root), tuple(u.index for u in todo[i : i + per_job]))
            for i in range(0, len(todo), per_job)
        ]
        columns = (
            TextColumn("[bold]render"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeRemainingColumn(),
        )
        with Progress(*columns, disable=not progress, transient=False) as bar:
            task = bar.add_task(
                "render",
                total=plan.n_rows,
                completed=plan.n_rows - sum(u.stop - u.start for u in todo),
                rate="",
            )

            def on_result(item: tuple[int, str, tuple[int, ...]], rows: int) -> None:
                nonlocal rendered
                rendered += rows
                dt = time.perf_counter() - t0
                bar.update(task, advance=rows, rate=f"{rendered / max(dt, 1e-9):.0f} img/s")

            def split(job: tuple[int, str, tuple[int, ...]]) -> list[tuple[int, str, tuple[int, ...]]]:
                finished = store.done_units(root)
                return [(u, job[1], (u,)) for u in job[2] if u not in finished]

            try:
                ex.run(render_job, jobs, on_result, split=split)
            except WorkerDiedOn as err:
                finished = store.done_units(root)
                lost = sorted(u for u in err.keys if u not in finished)
                raise WorkerDied(
                    f"a worker died twice while rendering unit(s) {', '.join(map(str, lost))}; "
                    f"{len(finished)} of {len(plan.units)} units are done and kept; run again to retry."
                ) from None
    seconds = time.perf_counter() - t0
    now = store.done_units(root)
    rendered = sum(u.stop - u.start for u in plan.units if u.index in now and u.index not in done)
    summary = RenderSummary(root, plan.n_rows, rendered, len(done), seconds, store.size_on_disk(root))
    if todo:  # a run with nothing to do writes nothing (a complete dataset may be read-only)
        write_json_atomic(
            root / "run.json",
            {"rendered": rendered, "seconds": seconds, "workers": workers, "executor": executor},
        )
    return summary


def info(root: str | Path) -> dict[str, Any]:
    """What a dataset holds and how it was made."""
    root = Path(root)
    manifest = store.read_manifest(root)
    if manifest is None:
        raise MissingInput(f"{root} holds no dataset (no {store.MANIFEST}).")
    done = store.done_units(root)
    cfg = manifest["config"]
    return {
        "path": str(root),
        "rows": manifest["rows"],
        "units": f"{len(done)}/{manifest['units']} done",
        "runways": cfg["runways"],
        "conditions": cfg["conditions"],
        "states": cfg["states"]["mode"],
        "resolution": "x".join(map(str, cfg["resolution"])),
        "seed": cfg["seed"],
        "code_version": manifest["code_version"],
        "digest": manifest["digest"],
        "size_mb": round(store.size_on_disk(root) / 1e6, 1),
    }
