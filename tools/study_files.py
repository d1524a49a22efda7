"""The study files shipped with the workbench, found by name (`workbench study quickstart`) or by path.

The checkout keeps them in the top-level ``studies/``; a wheel carries the same folder inside the
package as ``tools/studies/`` (``setup.py`` maps it, as it maps ``assets/`` for the runway specs),
so an installed workbench runs its studies outside any checkout.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from airsim.infra.errors import InputError

__all__ = ["STUDIES", "names", "study_file"]

_PACKAGE = Path(str(files("tools")))
_SHIPPED = _PACKAGE / "studies"  # inside a wheel
STUDIES = _SHIPPED if _SHIPPED.is_dir() else _PACKAGE.parent / "studies"


def names() -> list[str]:
    """The shipped studies' names (their file names without ``.toml``), sorted."""
    return sorted(p.stem for p in STUDIES.glob("*.toml"))


def study_file(name_or_path: str | Path) -> Path:
    """The study file ``name_or_path`` names: an existing path as given, else the shipped study of that name.

    Anything that looks like a path (a folder part or a ``.toml`` suffix) is returned as it is, so
    `load_study` reports a missing file; an unknown bare name lists the shipped studies.
    """
    path = Path(name_or_path)
    if path.exists() or path.suffix == ".toml" or len(path.parts) != 1:
        return path
    shipped = STUDIES / f"{path.name}.toml"
    if shipped.is_file():
        return shipped
    raise InputError(
        f"`study` must be a study file or a shipped study ({', '.join(names())}); got {str(name_or_path)!r}."
    )
