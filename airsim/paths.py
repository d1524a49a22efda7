"""Paths built from the package root (never from the working directory) and the cache folder."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
ASSETS = REPO_ROOT / "assets"
RUNWAY_SPECS = ASSETS / "runways"


def cache_dir() -> Path:
    """Where regenerable artifacts (painted textures) live; ``WORKBENCH_CACHE`` overrides."""
    root = Path(os.environ.get("WORKBENCH_CACHE", Path.home() / ".cache" / "runway-workbench"))
    root.mkdir(parents=True, exist_ok=True)
    return root
