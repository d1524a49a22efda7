"""Saved models: a dict of tensors (``.pt``, read with ``torch.load(weights_only=True)``) beside a
JSON card that names its schema and records the weights' SHA-256.

Every saved model of the workbench (controllers, failure detectors, SCOD sketches, tubes)
writes and reads through these functions, so every one refuses the same things in one line:
a missing file, a damaged card, another schema, a card without (or with another) weights
hash, a file that is not a tensor dict, weights of another architecture, unknown arguments.
Writing follows the output rule (``airsim.infra.outputs``): an existing model is replaced only with
``overwrite=True``, and never a file that is not a saved model.
A model saved as a folder (a tube, a speed tube) holds ``model.pt`` beside its card, whose
name has one home, ``airsim.infra.outputs.CARD`` (there because this module imports ``airsim.infra.outputs``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import torch

from airsim.infra.errors import InputError, MissingInput
from airsim.infra.outputs import OutputRefused, claim_file
from airsim.infra.provenance import read_json, sha256_file, write_json_atomic

T = TypeVar("T")


def pair_paths(path: str | Path) -> tuple[Path, Path]:
    """(weights, card) of ``path`` given as ``NAME``, ``NAME.pt`` or ``NAME.json``."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".pt", ".json") else p
    return stem.with_name(stem.name + ".pt"), stem.with_name(stem.name + ".json")


def write_weights(path: Path, tensors: Mapping[str, torch.Tensor]) -> str:
    """Write ``tensors`` to ``path`` atomically (temporary file, then rename); returns its SHA-256."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:  # a file object: the archive's root is "archive", not the temporary name,
        torch.save(
            {k: v.detach().cpu().clone() for k, v in tensors.items()}, f
        )  # so equal weights hash equal
    os.replace(tmp, path)
    return sha256_file(path)


def claim_pair(
    path: str | Path, *, overwrite: bool = False, option: str = "path", schema: str | None = None
) -> tuple[Path, Path]:
    """(weights, card) of the model ``path`` after checking both may be written (``claim_file``); writes nothing.

    An existing model is replaced only with ``overwrite``, and only if it is a saved model (its
    card names ``schema``, or any schema when None): a file of the user's is never replaced.
    """
    p = Path(path).expanduser()
    if p.is_dir() or p.name in ("", ".", ".."):
        raise OutputRefused(
            f"`{option}` must name a model (NAME writes NAME.pt and NAME.json); {str(path)!r} is a folder."
        )
    weights, card_path = pair_paths(p)
    for f in (weights, card_path):
        claim_file(f, overwrite=overwrite, option=option)
    if weights.exists() or card_path.exists():  # overwrite: only a saved model goes
        try:
            found = json.loads(card_path.read_bytes()).get("schema") if card_path.is_file() else None
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            found = None
        if not isinstance(found, str) or (schema is not None and found != schema):
            what = f"a {found} model" if isinstance(found, str) else "no saved model"
            raise OutputRefused(
                f"`{option}` {path} must be a saved {schema or 'model'} to be replaced; {weights.name}/"
                f"{card_path.name} hold {what}, so they are kept (choose another {option})."
            )
    return weights, card_path


def write_pair(
    path: str | Path, tensors: Mapping[str, torch.Tensor], card: dict[str, Any], *, overwrite: bool = False
) -> Path:
    """Write ``NAME.pt`` and ``NAME.json`` (``card`` plus ``weights`` and ``weights_sha256``); returns the ``.pt``.

    An existing model at ``path`` is replaced only with ``overwrite`` (``claim_pair``).
    """
    weights, card_path = claim_pair(path, overwrite=overwrite, schema=card.get("schema"))
    digest = write_weights(weights, tensors)
    write_json_atomic(card_path, {**card, "weights": weights.name, "weights_sha256": digest})
    return weights


def read_card(card_path: Path, weights: Path, schema: str, what: str) -> dict[str, Any]:
    """The card at ``card_path`` after checking both files exist, its schema and the weights' hash."""
    for p in (weights, card_path):
        if not p.is_file():
            raise MissingInput(
                f"`path` must name a saved {what} ({weights.name} and {card_path.name}); {p} is missing."
            )
    card = read_json(card_path, f"the card of the {what}")
    if card.get("schema") != schema:
        raise InputError(f"`schema` of {card_path} must be {schema!r}; got {card.get('schema')!r}.")
    recorded = card.get("weights_sha256")
    if not isinstance(recorded, str):
        raise InputError(
            f"{card_path} must record `weights_sha256` of {weights.name}; it has none, so the weights "
            "cannot be checked (save the model again)."
        )
    if recorded != sha256_file(weights):
        raise InputError(
            f"`weights_sha256` of {card_path} must match {weights.name}; the weights were changed."
        )
    return card


def read_pair(path: str | Path, schema: str, what: str) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """(card, tensors) of the model saved at ``path``, every check of ``read_card`` and ``read_tensors`` passed."""
    weights, card_path = pair_paths(path)
    card = read_card(card_path, weights, schema, what)
    return card, read_tensors(weights)


def read_tensors(path: Path, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """The dict of tensors in ``path`` (``weights_only=True``); anything else is a one-line ``InputError``."""
    try:
        obj = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # truncated zip, a pickle of other objects, not a torch file at all
        first = (str(err).strip().splitlines() or [type(err).__name__])[0].split(". ")[0][:120]
        raise InputError(
            f"{path} must be a torch file of tensors (a state_dict); it cannot be read safely: {first}"
        ) from None
    if not isinstance(obj, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in obj.items()
    ):
        raise InputError(f"{path} must hold a state_dict (names to tensors); got a {type(obj).__name__}.")
    return obj


def load_state(module: torch.nn.Module, tensors: Mapping[str, torch.Tensor], where: Path) -> None:
    """``module.load_state_dict(tensors)``; weights of another architecture are a one-line ``InputError``."""
    try:
        module.load_state_dict(tensors)
    except RuntimeError as err:
        first = str(err).strip().splitlines()
        detail = first[1].strip() if len(first) > 1 else first[0]
        raise InputError(
            f"{where} must hold weights of the architecture its card names; they do not fit ({detail[:160]})."
        ) from None


def build(
    factory: Callable[..., T],
    kwargs: Mapping[str, Any],
    where: Path,
    field: str = "arch_kwargs",
    what: str = "",
) -> T:
    """``factory(**kwargs)``; unknown or bad arguments recorded in a card are a one-line ``InputError``."""
    if not isinstance(kwargs, Mapping):
        raise InputError(f"`{field}` of {where} must be an object of arguments; got {kwargs!r}.")
    try:
        return factory(**kwargs)
    except TypeError as err:
        name = what or getattr(factory, "__name__", "the model")
        raise InputError(
            f"`{field}` of {where} must be arguments of {name}; got {dict(kwargs)} ({err})."
        ) from None
