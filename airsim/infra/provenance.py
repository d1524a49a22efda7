"""Provenance and safe JSON for every artifact: the code version that wrote it, atomic writes,
and reads that name the file when it is damaged."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from pathlib import Path
from typing import Any

from airsim.infra.errors import InputError
from airsim.infra.paths import REPO_ROOT, is_checkout


def code_version() -> str:
    """Package version and git commit (with '+dirty' for local changes) of the code that wrote an artifact."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("runway-workbench")
    except PackageNotFoundError:
        v = "unknown"
    if not is_checkout():  # an installed wheel: its version is the whole story
        return v
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=5
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha = ""
    return f"{v}+{sha}" if sha else v


# the packages whose versions decide an artifact's bits: renders (mujoco, its GL through numpy, opencv's
# resizes) and training (torch); two runs of one config on other versions may differ
RESULT_PACKAGES = ("mujoco", "numpy", "opencv-python-headless", "torch")


def packages() -> dict[str, str]:
    """Installed versions of ``RESULT_PACKAGES`` ("missing" for one not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in RESULT_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "missing"
    return out


def packages_text(found: dict[str, str]) -> str:
    """``'mujoco 4.2.0, numpy 2.4.6, ...'``, or "not recorded" for a record written before they were kept."""
    return ", ".join(f"{k} {v}" for k, v in found.items()) if found else "not recorded"


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to a temporary file and rename it: a killed writer leaves the old file or none."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True))
    os.replace(tmp, path)


def read_json(path: str | Path, what: str = "file") -> dict[str, Any]:
    """The JSON object in ``path``; a damaged or non-object file is an ``InputError`` naming it."""
    p = Path(path)
    try:
        obj = json.loads(p.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{what} {p} is not valid JSON ({err}); restore it or write it again.") from None
    if not isinstance(obj, dict):
        raise InputError(f"{what} {p} must hold a JSON object; got a {type(obj).__name__}.")
    return obj


def sha256_file(path: str | Path) -> str:
    """SHA-256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
