"""Trained controllers on disk: ``NAME.pt`` (a torch ``state_dict``) beside ``NAME.json`` (its card).

The card names the architecture and its arguments, the output normalisation, the control
law, the SHA-256 of the weights file, and whatever the caller adds (metrics, training data
hash, capture resolution). Loading uses ``torch.load(weights_only=True)``: no pickled objects.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from airsim.taxinet import controller
from airsim.taxinet.controller import VisionController
from airsim.taxinet.networks import OUTPUTS, TaxiNetwork, architecture, build

SCHEMA = "taxinet-controller/1"
RESERVED = (
    "schema",
    "arch",
    "arch_kwargs",
    "outputs",
    "normalisation",
    "control_law",
    "weights",
    "weights_sha256",
)


def _paths(path: str | Path) -> tuple[Path, Path]:
    """(weights, card) paths of ``path`` given as ``NAME``, ``NAME.pt`` or ``NAME.json``."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".pt", ".json") else p
    return stem.with_name(stem.name + ".pt"), stem.with_name(stem.name + ".json")


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray | torch.Tensor):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(
        f"`card` values must be JSON numbers, strings, lists or dicts; got {type(value).__name__}."
    )


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save(model: TaxiNetwork | VisionController, path: str | Path, card: dict[str, Any] | None = None) -> Path:
    """Write ``model``'s weights (``.pt``) and card (``.json``) at ``path``; returns the ``.pt`` path.

    ``card`` adds entries (e.g. ``{"metrics": {...}, "resolution": [360, 200]}``); the keys in
    ``RESERVED`` are written by this function and may not be given.
    """
    net = model.model if isinstance(model, VisionController) else model
    if not isinstance(net, TaxiNetwork):
        raise TypeError(f"`model` must be a TaxiNetwork or VisionController; got {type(model).__name__}.")
    extra = dict(card or {})
    clash = sorted(set(extra) & set(RESERVED))
    if clash:
        raise ValueError(
            f"`card` must not set the reserved keys {', '.join(RESERVED)}; got {', '.join(clash)}."
        )
    weights, card_path = _paths(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    torch.save(state, weights)
    full = {
        "schema": SCHEMA,
        "arch": net.arch,
        "arch_kwargs": net.arch_kwargs,
        "outputs": list(OUTPUTS),
        "normalisation": {"out_mean": net.out_mean.tolist(), "out_std": net.out_std.tolist()},
        "control_law": {
            "gain_cte_deg_per_m": controller.GAIN_CTE_DEG_PER_M,
            "gain_he": controller.GAIN_HE,
            "max_steer_deg": controller.MAX_STEER_DEG,
        },
        "weights": weights.name,
        "weights_sha256": _sha256(weights),
        **extra,
    }
    card_path.write_text(json.dumps(full, indent=2, default=_jsonable) + "\n")
    return weights


def load(path: str | Path, device: str | torch.device = "cpu") -> VisionController:
    """The ``VisionController`` saved at ``path`` (``NAME``, ``NAME.pt`` or ``NAME.json``)."""
    weights, card_path = _paths(path)
    for p in (weights, card_path):
        if not p.is_file():
            raise FileNotFoundError(
                f"`path` must name a saved controller (NAME.pt and NAME.json); {p} is missing."
            )
    card = json.loads(card_path.read_text())
    if card.get("schema") != SCHEMA:
        raise ValueError(f"`schema` of {card_path} must be {SCHEMA!r}; got {card.get('schema')!r}.")
    if card.get("weights_sha256") not in (None, _sha256(weights)):
        raise ValueError(
            f"`weights_sha256` of {card_path} must match {weights.name}; the weights were changed."
        )
    architecture(card["arch"])
    net = build(card["arch"], **card.get("arch_kwargs", {}))
    net.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    return VisionController(net, card=card, device=device)
