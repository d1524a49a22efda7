"""Changes to a study file from the command line: ``--config FILE`` (TOML tables laid over it) and ``--set key=value``.

Both read into the study's own tables before its stage configs are validated, so a change meets
the same pydantic config (and the same error) as the study file's text: ``--set tube.iterations=500``
is ``[tube] iterations = 500``, ``--set detector.train.n=100`` is ``[detector.train] n = 100``.
A value is read as a TOML value (``500``, ``0.25``, ``true``, ``["KMWH", "KATL"]``), else as
the text itself (``--set tube.preset=fast``). Later changes win: the ``--config`` files in order,
then each ``--set``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from airsim.infra.errors import InputError

__all__ = ["apply", "overrides", "parse_set", "read_config"]


def parse_set(text: str) -> dict[str, Any]:
    """``stage.key=value`` (``key`` may go deeper: ``stage.sub.key``) -> ``{stage: {key: value}}``."""
    key, sep, value = text.partition("=")
    parts = [p.strip() for p in key.split(".")]
    if not sep or len(parts) < 2 or not all(parts):
        raise InputError(f"`--set` must be STAGE.KEY=VALUE, e.g. tube.iterations=500; got {text!r}.")
    try:
        parsed: Any = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()  # a bare word: the text itself
    out: dict[str, Any] = {parts[-1]: parsed}
    for p in reversed(parts[:-1]):
        out = {p: out}
    return out


def read_config(path: str | Path) -> dict[str, Any]:
    """A ``--config`` file: TOML tables named after stages, laid over the study file's."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise InputError(f"`--config` {p} cannot be read: {err.strerror or err}.") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise InputError(f"`--config` must be a TOML file; {p}: {err}.") from None


def apply(base: dict[str, Any], change: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``change`` laid over it: tables merge key by key, any other value replaces."""
    out = dict(base)
    for k, v in change.items():
        out[k] = apply(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def overrides(configs: Sequence[str | Path] = (), sets: Sequence[str] = ()) -> dict[str, Any]:
    """Every change in order (the ``--config`` files, then each ``--set``) as one set of tables."""
    out: dict[str, Any] = {}
    for c in configs:
        out = apply(out, read_config(c))
    for s in sets:
        out = apply(out, parse_set(s))
    return out
