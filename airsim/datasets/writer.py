"""``render_dataset``: render a dataset unit by unit into zarr, resumably, on a local pool or Ray.

One writer at a time: the driver holds the store's lock (``lock.writer_lock``) for the whole run,
and a worker writes a unit only into the store it started on (its ``store_id``).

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

from airsim.datasets import integrity, layout, limits, lock, store
from airsim.datasets.config import SCHEMA_VERSION, DatasetConfig, Plan
from airsim.datasets.config_diff import differences
from airsim.infra.errors import InputError
from airsim.infra.outputs import claim_output, remove_written
from airsim.infra.provenance import code_version, packages, packages_text, write_json_atomic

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
    restored: tuple[str, ...] = ()  # metadata files and per-row chunks written again from the config

    @property
    def rate(self) -> float:
        return self.rendered / self.seconds if self.seconds > 0 else 0.0


# every unit's chunk is written, even an all-black one (its marker records the chunk file), and
# zarr's scan for chunks equal to the fill value, ~1 ms a 360 x 200 frame, is skipped
WRITE_CONFIG: Any = {"write_empty_chunks": True}
Job = tuple[int, str, tuple[int, ...], str]  # (key, store folder, unit indices, store id)


def _create(root: Path, plan: Plan) -> str:
    """Make a new store in ``root``: its layout, its done folder, then (last) its manifest; returns its id.

    A creation that fails (a full disk, an interrupt) removes what it wrote: no half-made store stays.
    """
    cfg = plan.config
    manifest = {
        "kind": "image-dataset",
        "schema_version": SCHEMA_VERSION,
        "digest": plan.digest(),
        "identity": plan.identity(),
        "config": plan.config.model_dump(mode="json"),
        "seeds": {"states": cfg.seed},
        "code_version": code_version(),
        "packages": packages(),
        "rows": plan.n_rows,
        "units": len(plan.units),
        "store_id": lock.new_store_id(),
    }
    try:
        layout.create(root, plan)
        (root / store.DONE).mkdir(parents=True, exist_ok=True)
        write_json_atomic(root / store.MANIFEST, manifest)
    except BaseException:
        try:
            _replace(root)
        except (OSError, InputError) as err:  # the error that stopped the creation is the one to say
            log.warning("could not remove the half-made store in %s: %s", root, err)
        raise
    return str(manifest["store_id"])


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


def prepare(plan: Plan, out: Path, overwrite: bool = False) -> tuple[dict[int, str], str, list[str]]:
    """Create the store in ``out`` (claimed and locked by the caller), or find where a resume starts.

    Returns the units already done, the store's id, and what was written again from the config.
    ``overwrite`` replaces only a dataset of another config. On a resume, metadata and per-row
    chunks that no longer match the config are written again (``integrity.restore``); when the
    images' metadata was, every unit is verified against its marker before it counts as done;
    done units whose chunk file is missing or has changed size are un-marked. The run renders
    every unit not done.
    """
    manifest = store.read_manifest(out)
    if manifest is not None and manifest.get("digest") != plan.digest():
        if not overwrite:
            raise DatasetMismatch(
                f"{out} holds a different dataset ({differences(manifest.get('identity', {}), plan.identity())}); "
                "use --overwrite to replace it."
            )
        manifest = None  # replaced below
    if manifest is None:
        _replace(out)  # an old dataset, or what a killed creation left (claim_output: only dataset entries)
        return {}, _create(out, plan), []
    if (now := packages()) != manifest.get("packages", now):  # resumed on other versions: bits may differ
        log.warning(
            "%s was started with %s; resuming on %s", out, *map(packages_text, (manifest["packages"], now))
        )
    swept = store.sweep_partials(out)
    if swept:
        log.info("swept %d orphan .partial chunk files", swept)
    restored = integrity.restore(out, plan)
    for what in restored:
        log.warning("%s: %s was damaged; written again from the config", out, what)
    records = store.done_records(out)
    bad = set(store.damaged_on_disk(out, records))
    if layout.meta_file(layout.IMAGES) in restored:  # its chunks were kept: each must match its marker
        bad |= set(integrity.damaged_units(out))
    for index in sorted(bad & set(records)):
        log.warning("unit %d's chunk is missing or damaged; rendering it again", index)
        store.marker(out, index).unlink(missing_ok=True)
        del records[index]
    return store.digests(records), str(manifest.get("store_id", "")), restored


# --- the worker side ---------------------------------------------------------------------------
UNITS_PER_JOB = 4  # units handed to a worker at once (pipelined: render one while the last is written)
_WORKER: dict[Any, Any] = {}  # per worker process: the open store, the plan, one sensor per runway


def _worker_plan(root: str, ident: str) -> tuple[Plan, Any]:
    if _WORKER.get("store") != (root, ident):
        manifest = store.load_manifest(Path(root))
        lock.check_same(str(manifest.get("store_id", "")), ident, Path(root))
        _WORKER.update(
            store=(root, ident),
            plan=Plan(DatasetConfig.model_validate(manifest["config"])),
            images=zarr.open_array(str(Path(root) / "images"), mode="r+").with_config(WRITE_CONFIG),
        )
    return _WORKER["plan"], _WORKER["images"]


def _sensor(spec: Any, config: DatasetConfig) -> Any:
    from airsim.camera.sensor import Sensor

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
    states = plan.row_states(rw, st)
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
    root: str, ident: str, images: Any, plan: Plan, index: int, pixels: np.ndarray, states: np.ndarray
) -> None:
    """Write a unit's chunk, then (only then) its done-marker with the digests of all its rows.

    Only into the store this run started on: one deleted or replaced meanwhile is left alone.
    """
    unit = plan.units[index]
    lock.check_same(store.store_id(Path(root)), ident, Path(root))
    images[unit.start : unit.stop] = pixels
    rows = layout.row_values(
        plan, unit.start, unit.stop
    )  # as the driver wrote them (the state's is in crc32c)
    size = store.chunk_file(Path(root), index).stat().st_size
    write_json_atomic(
        store.marker(Path(root), index),
        {
            "crc32c": store.unit_crc(pixels, states),
            "crc32c_arrays": {n: store.rows_crc(rows[n]) for n in layout.ROW_ARRAYS if n != "state"},
            "rows": [unit.start, unit.stop],
            "chunk_bytes": size,
        },
    )


def render_job(item: Job) -> int:
    """Render and write the units of a job; returns how many rows it wrote.

    Each unit's chunk is compressed and written on a background thread while the next unit
    renders (compression costs about as much as rendering); a unit's marker is written only
    after its chunk, so a killed job leaves complete units or none.
    """
    from concurrent.futures import ThreadPoolExecutor

    _, root, indices, ident = item
    plan, images = _worker_plan(root, ident)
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
            pending = writer.submit(_write_unit, root, ident, images, plan, index, pixels, states)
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
    """Render ``config`` into ``out`` (resuming whatever is already there), as its one writer; returns a summary.

    Raises ``lock.StoreBusy`` when another writer holds the store, ``lock.StoreReplaced`` when
    the store is deleted or replaced while this run writes it, and ``limits.ResourceExhausted``
    for a full disk or a file-size limit (the finished units are kept, and a rerun resumes).
    """
    from airsim.infra.executors import make_executor

    # everything that can refuse comes first: the executor (and a Ray cluster's connection), the
    # states, the output folder, its lock; only then may `overwrite` replace an old dataset
    ex = make_executor(executor, workers=workers, address=address)
    ex.connect()
    plan = Plan(config)
    plan.warn_outside_domain()
    # a store killed while it was created (zarr's own .partial files, our .tmp ones) is created again
    root = claim_output(out, "image-dataset", allowed=(*store.ENTRIES, lock.LOCK, "*.partial", ".*.tmp"))
    root.mkdir(parents=True, exist_ok=True)
    with lock.writer_lock(root):
        try:
            done, ident, restored = prepare(plan, root, overwrite=overwrite)
            seconds = _render(plan, root, ident, done, ex, workers, progress)
        except OSError as err:
            kept = f"{len(store.done_units(root))} of {len(plan.units)} units are done and kept"
            limit = limits.resource_error(err, root, kept)
            if limit is None:
                raise
            raise limit from None
        now = store.done_units(root)
        rendered = sum(u.stop - u.start for u in plan.units if u.index in now and u.index not in done)
        if len(done) < len(plan.units):  # a run with nothing to do writes nothing
            write_json_atomic(
                root / "run.json",
                {"rendered": rendered, "seconds": seconds, "workers": workers, "executor": executor},
            )
    return RenderSummary(
        Path(out), plan.n_rows, rendered, len(done), seconds, store.size_on_disk(root), tuple(restored)
    )


def _render(
    plan: Plan, root: Path, ident: str, done: dict[int, str], ex: Any, workers: int, progress: bool
) -> float:
    """Render every unit not ``done`` into the store ``ident`` at ``root`` on ``ex``; returns the seconds taken."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from airsim.infra.executors import WorkerDied, WorkerDiedOn

    todo = [u for u in plan.units if u.index not in done]
    t0 = time.perf_counter()
    if not todo:
        return 0.0
    per_job = max(1, min(UNITS_PER_JOB, len(todo) // max(1, 2 * workers)))
    jobs: list[Job] = [
        (todo[i].index, str(root), tuple(u.index for u in todo[i : i + per_job]), ident)
        for i in range(0, len(todo), per_job)
    ]
    columns = (
        TextColumn("[bold]render"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeRemainingColumn(),
    )
    rendered = 0
    with Progress(*columns, disable=not progress, transient=False) as bar:
        task = bar.add_task(
            "render", total=plan.n_rows, completed=plan.n_rows - sum(u.stop - u.start for u in todo), rate=""
        )

        def on_result(item: Job, rows: int) -> None:
            nonlocal rendered
            rendered += rows
            dt = time.perf_counter() - t0
            bar.update(task, advance=rows, rate=f"{rendered / max(dt, 1e-9):.0f} img/s")

        def split(job: Job) -> list[Job]:
            finished = store.done_units(root)
            return [(u, job[1], (u,), job[3]) for u in job[2] if u not in finished]

        try:
            ex.run(render_job, jobs, on_result, split=split)
        except WorkerDiedOn as err:
            finished = store.done_units(root)
            lost = sorted(u for u in err.keys if u not in finished)
            raise WorkerDied(
                f"a worker died twice while rendering unit(s) {', '.join(map(str, lost))}; "
                f"{len(finished)} of {len(plan.units)} units are done and kept; run again to retry."
            ) from None
        except lock.StoreReplaced:
            raise
        except Exception:  # a write that failed because the store went away says so
            gone = lock.replaced(store.store_id(root), ident, root)
            if gone is None:
                raise
            raise gone from None
    lock.check_same(store.store_id(root), ident, root)  # replaced after the last unit was handed out
    return time.perf_counter() - t0


def info(root: str | Path) -> dict[str, Any]:
    """What a dataset holds and how it was made."""
    root = Path(root)
    manifest = store.load_manifest(root)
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
