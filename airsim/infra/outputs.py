"""The one rule for output folders: a command writes only into a folder that is new, empty, or
already holds its own kind of artifact, and never into the working directory or a folder above it.

Every artifact folder says what it is: ``manifest.json`` carries a ``kind`` (datasets) or a
``schema`` such as ``trajectories/1``; a tube's ``card.json`` carries ``tube/1``; a report
folder holds ``report.md`` beside ``metrics.json``. ``artifact_kind`` reads that, and
``claim_output`` refuses a folder holding another kind, or files of no kind at all (the
user's own), before anything is written or deleted. ``claim_file`` is the same rule for one
file (a figure, a recording, a saved model): an existing file is replaced only on request, and
``remove_written`` lets an overwrite delete only the files its writer wrote.
"""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

from airsim.infra.errors import InputError

# The files by which an artifact folder says what it is; ``CARD`` is also the card of every model saved as a
# folder (a tube, a speed tube: ``model.pt`` beside it). Their one home: every other module imports them.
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


def overwrite_hint(option: str) -> str:
    """How a caller asks for a replacement: ``--overwrite`` on the command line, ``overwrite=True`` in Python."""
    return "--overwrite" if option.startswith("--") else "overwrite=True"


def claim_output(
    folder: str | Path,
    kind: str,
    *,
    option: str = "--out",
    allowed: Sequence[str] = (),
    overwrite: bool | None = None,
) -> Path:
    """Check that ``folder`` may receive an artifact of ``kind``; returns it resolved. Writes nothing.

    Accepted: a folder that does not exist yet (its parent must be writable), an empty folder,
    a folder whose artifact is ``kind``, or one whose entries all match ``allowed`` (glob
    patterns of what the command itself writes there, for composite outputs). A folder that
    already holds ``kind`` is accepted as it is for writers that resume or update it
    (``overwrite=None``); a writer that replaces it passes its caller's ``overwrite``, and
    ``False`` refuses it.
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
        if overwrite is False:
            raise OutputRefused(
                f"`{option}` {folder} already holds {kind}; pass {overwrite_hint(option)} to replace it, "
                f"or choose another {option} (nothing was written)."
            )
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


def claim_file(
    path: str | Path, *, overwrite: bool = False, option: str = "--out", suffixes: Sequence[str] = ()
) -> Path:
    """Check that the file ``path`` may be written; returns it resolved. Writes nothing.

    Refused: a folder, a name not ending in one of ``suffixes`` (when given), a place that cannot
    be created or written, and an existing file unless ``overwrite`` (the user asked to replace it).
    """
    p = Path(path).expanduser()
    if p.is_dir():
        raise OutputRefused(f"`{option}` must name a file; {path} is a folder.")
    if suffixes and p.suffix.lower() not in suffixes:
        raise OutputRefused(f"`{option}` must end in {' or '.join(suffixes)}; got {str(path)!r}.")
    if p.exists() or p.is_symlink():
        if not overwrite:
            raise OutputRefused(
                f"`{option}` {path} exists; pass {overwrite_hint(option)} to replace it, or choose another "
                f"{option} (nothing was written)."
            )
        if not os.access(p, os.W_OK):
            raise OutputRefused(f"`{option}` {path} is not writable.")
        return p.resolve()
    parent = next(q for q in p.resolve().parents if q.exists())
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise OutputRefused(f"`{option}` {path} cannot be created: {parent} is not a writable folder.")
    return p.resolve()


def remove_written(
    folder: str | Path, entries: Sequence[str], is_own: Callable[[str], bool], *, option: str = "--out"
) -> None:
    """Remove ``entries`` of ``folder``, but only what its writer wrote: an overwrite never deletes a user's file.

    A file entry is removed as it is; inside a folder entry every file's path relative to
    ``folder`` (``images/c/0/0/0/0``) must pass ``is_own``. One file that does not (or a link)
    refuses the whole removal before anything is deleted, naming it.
    """
    root = Path(folder)
    trees = []
    for name in entries:
        p = root / name
        if p.is_symlink() or not p.is_dir():
            continue
        for dirpath, dirnames, filenames in os.walk(p):
            for f in [*filenames, *(d for d in dirnames if (Path(dirpath) / d).is_symlink())]:
                q = Path(dirpath) / f
                rel = q.relative_to(root).as_posix()
                if q.is_symlink() or not is_own(rel):
                    raise OutputRefused(
                        f"`{option}` {folder} holds a file the workbench did not write ({rel}); move it out, "
                        "then run the same command again (nothing was removed)."
                    )
        trees.append(p)
    for p in trees:
        shutil.rmtree(p)
    for name in entries:
        p = root / name
        if p.is_symlink() or p.is_file():
            p.unlink()
