"""What a finished study stage left on disk, and whether it is still there: the check before a skip.

When a stage finishes, ``fingerprint`` records each of its artifacts in ``stage.json``: the
SHA-256 of every file (a model's ``.pt`` by the hash its card carries), and, for an image
dataset, its done-markers (their digests and count) in place of its image chunks, which are
gigabytes. Before the study skips the stage as unchanged, ``problem`` checks the disk against
that record: a file missing or changed, a dataset unit whose chunk is missing or cut short
(the dataset's own cheap stat of each chunk against its marker), a unit no longer marked done.
Any of these reruns the stage, and the first is the reason the study prints.

Not part of an artifact: checkpoints of a finished training, files in progress (``*.tmp``,
``*.partial``), a dataset's ``run.json`` (timings) and hidden files.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
from pathlib import Path
from typing import Any

from airsim.infra.outputs import CARD
from airsim.infra.provenance import sha256_file

SKIPPED = ("checkpoints", "*.tmp", "*.partial", ".*", "run.json")  # names inside an artifact not recorded


def fingerprint(run_dir: Path, rel: str) -> dict[str, Any]:
    """The record of the artifact at ``run_dir / rel``: ``files`` (path -> SHA-256) and ``datasets``."""
    files: dict[str, str] = {}
    datasets: dict[str, dict[str, Any]] = {}
    for p in _paths_of(run_dir / rel):
        if p.is_dir():
            _walk(run_dir, p, files, datasets)
        elif p.is_file():
            files[_rel(run_dir, p)] = _file_hash(p)
    return {"files": files, "datasets": datasets}


def problem(run_dir: Path, stage_dir: Path, recorded: dict[str, Any]) -> str | None:
    """The first way the disk differs from an artifact's record (``fingerprint``), in a few words; None if none."""
    for rel, sha in recorded.get("files", {}).items():
        p = run_dir / rel
        if not p.is_file():
            return f"{_shown(run_dir, stage_dir, p)} is missing"
        if sha256_file(p) != sha:
            return f"{_shown(run_dir, stage_dir, p)} changed after the stage wrote it"
    for rel, want in recorded.get("datasets", {}).items():
        root = run_dir / rel
        got = _dataset_record(root)
        if got is None:
            return f"{_shown(run_dir, stage_dir, root)} holds no dataset any more"
        damaged = _damaged_chunks(root)
        if damaged:
            return f"{_shown(run_dir, stage_dir, damaged[0])} is missing or cut short"
        if got != want:
            return f"the done-markers of {_shown(run_dir, stage_dir, root)} changed (a unit is not done)"
    return None


def unrecorded_problem(run_dir: Path, stage_dir: Path, rel: str) -> str | None:
    """For a stage recorded before fingerprints: whether its artifact at ``rel`` is there and whole."""
    paths = _paths_of(run_dir / rel)
    for p in paths:
        if not p.exists():
            return f"{_shown(run_dir, stage_dir, p)} is missing"
    for p in paths:
        roots = [m.parent for m in p.rglob("manifest.json")] if p.is_dir() else []
        for root in roots:
            damaged = _damaged_chunks(root) if _dataset_record(root) is not None else []
            if damaged:
                return f"{_shown(run_dir, stage_dir, damaged[0])} is missing or cut short"
    return None


def digest(records: dict[str, dict[str, Any]]) -> str:
    """One hash of a stage's artifact records: what the stages that read them recorded as their input."""
    return hashlib.sha256(json.dumps(records, sort_keys=True).encode()).hexdigest()[:20]


def _paths_of(p: Path) -> list[Path]:
    """The paths an artifact names: itself, plus a model's card; a model named by its stem, its pair."""
    if p.suffix == ".pt" and p.with_suffix(".json").is_file():
        return [p, p.with_suffix(".json")]
    if not p.exists() and (p.with_name(p.name + ".pt").exists() or p.with_name(p.name + ".json").exists()):
        return [p.with_name(p.name + ".pt"), p.with_name(p.name + ".json")]
    return [p]


def _walk(run_dir: Path, folder: Path, files: dict[str, str], datasets: dict[str, dict[str, Any]]) -> None:
    """Record every file below ``folder``; a dataset's image chunks by its done-markers."""
    record = _dataset_record(folder)
    if record is not None:
        datasets[_rel(run_dir, folder)] = record
    for p in sorted(folder.iterdir()):
        if any(fnmatch.fnmatch(p.name, pat) for pat in SKIPPED):
            continue
        if record is not None and p.name in ("done", "images"):  # the markers' (and what they cover)
            if p.name == "images":  # its metadata is a file like any other; its chunks are the markers'
                for meta in p.glob("*.json"):
                    files[_rel(run_dir, meta)] = sha256_file(meta)
            continue
        if p.is_dir():
            _walk(run_dir, p, files, datasets)
        elif p.is_file():
            files[_rel(run_dir, p)] = _file_hash(p)


def _dataset_record(root: Path) -> dict[str, Any] | None:
    """An image dataset's done-markers as (count, hash of their digests); None where ``root`` holds none."""
    from airsim.datasets import store

    try:
        manifest = json.loads((root / store.MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("kind") != "image-dataset":
        return None
    done = store.done_units(root)
    blob = json.dumps(sorted(done.items()), sort_keys=True).encode()
    return {"units": len(done), "markers": hashlib.sha256(blob).hexdigest()}


def _damaged_chunks(root: Path) -> list[Path]:
    """The chunk files of done units that are missing or not the size their marker recorded."""
    from airsim.datasets import store

    return [store.chunk_file(root, i) for i in store.damaged_on_disk(root, store.done_records(root))]


def _file_hash(p: Path) -> str:
    """SHA-256 of a file; a model's weights by the hash its card carries (checked again on every skip)."""
    if p.suffix == ".pt":
        cards = [p.with_suffix(".json")] + ([p.parent / CARD] if p.name == "model.pt" else [])
        for card in cards:  # NAME.json, or a tube's CARD beside its model.pt
            try:
                recorded = json.loads(card.read_text()).get("weights_sha256")
            except (OSError, ValueError, AttributeError):
                continue
            if isinstance(recorded, str) and len(recorded) == 64:
                return recorded
    return sha256_file(p)


def _rel(run_dir: Path, p: Path) -> str:
    return str(p.relative_to(run_dir))


def _shown(run_dir: Path, stage_dir: Path, p: Path) -> str:
    """``p`` as the reason line shows it: relative to the stage's folder where it lies inside it."""
    try:
        return str(p.relative_to(stage_dir))
    except ValueError:
        return str(p.relative_to(run_dir)) if p.is_relative_to(run_dir) else str(p)


RECORD_KEY = "artifact_hashes"  # where stage.json keeps each artifact's fingerprint


def read_record(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """``(record, None)`` of a ``stage.json``; ``(None, None)`` where there is none, ``(None, why)`` if unreadable."""
    if not path.exists():
        return None, None
    try:
        rec = json.loads(path.read_bytes())
    except (OSError, ValueError) as err:  # damaged, truncated, not text, a folder
        return None, f"{path.name} cannot be read ({type(err).__name__})"
    ok = (
        isinstance(rec, dict)
        and isinstance(rec.get("key"), str)
        and isinstance(rec.get("result"), dict)
        and isinstance(rec["result"].get("artifacts", {}), dict)
        and all(isinstance(v, str) for v in rec["result"].get("artifacts", {}).values())
        and isinstance(rec.get(RECORD_KEY, {}), dict)
    )
    if not ok:
        return None, f"{path.name} is not a stage record"
    return rec, None


def record_artifacts(run_dir: Path, artifacts: dict[str, str]) -> dict[str, dict[str, Any]]:
    """Artifact name -> ``fingerprint``, for each artifact of a finished stage that exists."""
    return {
        name: fingerprint(run_dir, rel)
        for name, rel in artifacts.items()
        if any(p.exists() for p in _paths_of(run_dir / rel))
    }


def stale(run_dir: Path, stage_dir: Path, record: dict[str, Any]) -> str | None:
    """Why a stage recorded as done must run again (its artifacts are not what it left), or None."""
    recorded = record.get(RECORD_KEY)
    artifacts: dict[str, str] = record["result"].get("artifacts", {})
    for name, rel in artifacts.items():
        if recorded is None:  # recorded before fingerprints: it must at least be there, and whole
            why = unrecorded_problem(run_dir, stage_dir, rel)
        else:  # an artifact the stage did not write (absent when it finished) is nothing to check
            why = problem(run_dir, stage_dir, recorded[name]) if name in recorded else None
        if why:
            return why
    return None


def changed_input(
    prev: dict[str, Any], needs: tuple[str, ...] | list[str], outputs: dict[str, str], ran: list[str]
) -> str | None:
    """Why a stage's inputs are not those it read: an upstream stage's artifacts differ from its record."""
    inputs = prev.get("inputs")
    for n in needs:
        if isinstance(inputs, dict) and n in inputs:
            if inputs[n] != outputs[n]:
                return f"its input `{n}` changed"
        elif n in ran:  # recorded before inputs were: an upstream stage that ran again may differ
            return f"its input `{n}` ran again"
    return None
