"""A study file that extends another: ``extends = "quickstart.toml"`` takes that study's stages and settings.

The child's own tables are laid over the parent's key by key (``tools.study_overrides.apply``), so
a benchmark that runs one stage of the quickstart at a larger size is a few lines: its name, the
study it extends and the settings it raises. The path is relative to the child's file; a chain
of files may extend each other, never in a loop. When the child runs, every stage whose config
and inputs equal those of the parent's finished run is taken from that run
(``tools.study_links``), so only the changed stages and what depends on them do work.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from tools.stages.base import StudyError

__all__ = ["extended"]


def extended(
    raw: dict[str, Any], path: Path, seen: tuple[Path, ...] = ()
) -> tuple[dict[str, Any], str | None]:
    """``raw`` (the study file at ``path``) over the study it extends; and that study's name (None: it extends none)."""
    parent_ref = raw.pop("extends", None)
    if parent_ref is None:
        return raw, None
    if not isinstance(parent_ref, str) or not parent_ref.endswith(".toml"):
        raise StudyError(
            f"{path.name} `extends` must name a study file (a .toml path relative to it); got {parent_ref!r}."
        )
    parent_path = (path.parent / parent_ref).resolve()
    chain = (*seen, path.resolve())
    if parent_path in chain:
        raise StudyError(
            f"{path.name} `extends` = {parent_ref!r} makes a loop: {parent_path.name} extends it back."
        )
    try:
        parent_raw = tomllib.loads(parent_path.read_text())
    except FileNotFoundError:
        raise StudyError(f"{path.name} `extends` = {parent_ref!r}: {parent_path} does not exist.") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise StudyError(
            f"{path.name} `extends` = {parent_ref!r}: {parent_path.name} cannot be read ({err})."
        ) from None
    parent_raw, _ = extended(parent_raw, parent_path, chain)
    parent_name = parent_raw.get("name", parent_path.stem)
    parent_raw.pop("description", None)  # a child says what it is; it does not inherit the parent's words
    from tools.study_overrides import apply

    merged = apply(parent_raw, raw)
    merged["name"] = raw.get("name", path.stem)  # its own run folder, never the parent's
    return merged, str(parent_name)
