"""The one rule for output folders: a command writes only into a folder that is new, empty, or
already holds its own kind of artifact, and never into the working directory or a folder above it.

Every artifact folder says what it is: ``manifest.json`` carries a ``kind`` (datasets) or a
``schema`` such as ``trajectories/1``; a tube's ``card.json`` carries ``tube/1``; a report
folder holds ``report.md`` beside ``metrics.json``. ``artifact_kind`` reads that, and
``claim_output`` refuses a folder holding another kind, or files of no kind at all (the
user's own), before anything is written or deleted.
"""

from __future__ import annotations

import fnmatch
import json
import os
from collections.abc import Sequence
from pathlib import Path

from airsim.errors import InputError

MANIFEST, CARD = "manifest.json", "card.json"


class OutputRefused(InputError):
    """An output folder that a command must not write into."""


def artifact_kind(folder: str | Path) -> str | None:
    """What artifact ``folder`` holds (``image-dataset``, ``trajectories``, ``tube``, ``report``, ...) or None."""
    d = Path(folder)
    for name, keys in ((MANIFEST, ("kind", "schema")), (CARD, ("schema",))):
        p = d / name
        if not p.is_file():
            continue
        try:
            meta = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            return f"unreadable {name}"
        if isinstance(meta, dict):
            for k in keys:
                if isinstance(meta.get(k), str):
                    return str(meta[k]).split("/")[0]
    if (d / "report.md").is_file() and (d / "metrics.json").is_file():
        return "report"
    return None


def _is_cwd_or_above(path: Path) -> bool:
    cwd = Path.cwd().resolve()
    return path == cwd or path in cwd.parents


def claim_output(
    folder: str | Path, kind: str, *, option: str = "--out", allowed: Sequence[str] = ()
) -> Path:
    """Check that ``folder`` may receive an artifact of ``kind``; returns it resolved. Writes nothing.

    Accepted: a folder that does not exist yet (its parent must be writable), an empty folder,
    a folder whose artifact is ``kind``, or one whose entries all match ``allowed`` (glob
    patterns of what the command itself writes there, for composite outputs).
    """
    path = Path(folder).expanduser().resolve()
    if _is_cwd_or_above(path):
        raise OutputRefused(
            f"`{option}` must be a folder below the working directory or elsewhere, not the working "
            f"directory or a folder above it; got {str(folder)!r}."
        )
    if path.exists() and not path.is_dir():
        raise OutputRefused(f"`{option}` must be a folder; {folder} is a file.")
    if not path.exists():
        parent = next(p for p in path.parents if p.exists())
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise OutputRefused(f"`{option}` {folder} cannot be created: {parent} is not a writable folder.")
        return path
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputRefused(f"`{option}` {folder} is not writable.")
    found = artifact_kind(path)
    if found == kind:
        return path
    if found is not None:
        raise OutputRefused(
            f"`{option}` {folder} holds another kind of artifact ({found}), not {kind}; "
            f"choose another {option} (nothing was written)."
        )
    strays = [e.name for e in path.iterdir() if not any(fnmatch.fnmatch(e.name, pat) for pat in allowed)]
    if strays:
        raise OutputRefused(
            f"`{option}` {folder} is not empty and holds no {kind} (e.g. {sorted(strays)[0]!r}); "
            f"choose another {option} (nothing was written)."
        )
    return path
