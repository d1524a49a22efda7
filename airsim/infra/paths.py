"""Paths built from the package (never from the working directory): the shipped runway specs, the cache.

The runway specs live in the checkout's top-level ``assets/runways/``; a wheel carries the same
folder inside the package as ``airsim/assets/runways/`` (``setup.py`` maps it), so an installed
package finds them through ``importlib.resources`` and a checkout (or an editable install) next to
the package.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

PACKAGE = Path(str(files("airsim")))  # the installed package's folder (a checkout's airsim/)
REPO_ROOT = PACKAGE.parent  # the checkout, or site-packages for a wheel
_SHIPPED = PACKAGE / "assets"  # inside a wheel
ASSETS = _SHIPPED if _SHIPPED.is_dir() else REPO_ROOT / "assets"
RUNWAY_SPECS = ASSETS / "runways"


def is_checkout() -> bool:
    """Whether the package runs from a source checkout (a git work tree beside ``pyproject.toml``)."""
    return (REPO_ROOT / "pyproject.toml").is_file() and (REPO_ROOT / ".git").exists()


def cache_dir() -> Path:
    """Where regenerable artifacts (painted textures) live; ``WORKBENCH_CACHE`` overrides."""
    root = Path(os.environ.get("WORKBENCH_CACHE", Path.home() / ".cache" / "runway-workbench"))
    root.mkdir(parents=True, exist_ok=True)
    return root
