"""Stages a study takes from the finished run of the study it extends, instead of running them again.

A stage of the child whose key (its config and its upstream keys) equals that of a done, whole
stage of the parent's run is the same work: its folder is linked in file by file (hard links, a
copy where the disk refuses them), so the child's report and its later stages read it as their
own. The record says ``linked_from``; before such a stage runs again in the child its folder is
removed first (``unlink_before_rerun``), so no write of the child can reach the parent's files
through a shared link.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from airsim.infra.provenance import write_json_atomic
from tools import artifacts
from tools.stages.base import Stage

__all__ = ["LINKED_FROM", "take_from_parent", "unlink_before_rerun"]

LINKED_FROM = "linked_from"  # the record's key: the parent's stage folder it was taken from


def take_from_parent(stage: Stage, run_dir: Path, parent_dir: Path, key: str) -> Path | None:
    """Link ``stage``'s folder of ``parent_dir`` into ``run_dir`` if it is done as ``key`` and whole; the folder, or None.

    Nothing is taken where the child already has a folder for the stage (its own work, kept).
    """
    src, dst = parent_dir / stage.name, run_dir / stage.name
    if dst.exists() or parent_dir.resolve() == run_dir.resolve():
        return None
    rec, unreadable = artifacts.read_record(src / "stage.json")
    if rec is None or unreadable or rec.get("status") != "done" or rec.get("key") != key:
        return None
    if artifacts.stale(parent_dir, src, rec):
        return None
    tmp = dst.with_name(f".{dst.name}.linking")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp, symlinks=True, copy_function=_link_or_copy)
    rec[LINKED_FROM] = str(src.resolve())
    write_json_atomic(tmp / "stage.json", rec)  # a new file: the parent's record stays as it was
    os.replace(tmp, dst)
    return src


def unlink_before_rerun(sdir: Path, record: dict[str, object] | None) -> None:
    """Remove a linked stage's folder before the stage runs in the child (its files are the parent's too)."""
    if record is not None and record.get(LINKED_FROM) and sdir.is_dir():
        shutil.rmtree(sdir)


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:  # another file system, or one without hard links
        shutil.copy2(src, dst)
