"""Trained controllers on disk: ``NAME.pt`` (a torch ``state_dict``) beside ``NAME.json`` (its card).

The card names the architecture and its arguments, the output normalisation, the control
law, the SHA-256 of the weights file, and whatever the caller adds (metrics, training data
hash, capture resolution). Loading uses ``torch.load(weights_only=True)``: no pickled objects.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from airsim.infra import model_files
from airsim.infra.errors import InputError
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


def save(
    model: TaxiNetwork | VisionController,
    path: str | Path,
    card: dict[str, Any] | None = None,
    *,
    overwrite: bool = False,
) -> Path:
    """Write ``model``'s weights (``.pt``) and card (``.json``) at ``path``; returns the ``.pt`` path.

    ``card`` adds entries (e.g. ``{"metrics": {...}, "resolution": [360, 200]}``); the keys in
    ``RESERVED`` are written by this function and may not be given. A controller already at
    ``path`` is replaced only with ``overwrite=True`` (``airsim.infra.model_files.claim_pair``).
    """
    net = model.model if isinstance(model, VisionController) else model
    if not isinstance(net, TaxiNetwork):
        raise TypeError(f"`model` must be a TaxiNetwork or VisionController; got {type(model).__name__}.")
    extra = dict(card or {})
    clash = sorted(set(extra) & set(RESERVED))
    if clash:
        raise InputError(
            f"`card` must not set the reserved keys {', '.join(RESERVED)}; got {', '.join(clash)}."
        )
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
        **json.loads(json.dumps(extra, default=_jsonable)),
    }
    return model_files.write_pair(path, net.state_dict(), full, overwrite=overwrite)


def load(path: str | Path, device: str | torch.device = "cpu") -> VisionController:
    """The ``VisionController`` saved at ``path`` (``NAME``, ``NAME.pt`` or ``NAME.json``)."""
    card, state = model_files.read_pair(path, SCHEMA, "controller")
    weights, _ = model_files.pair_paths(path)
    architecture(card.get("arch", ""))
    arch = card["arch"]
    net = model_files.build(
        lambda **kw: build(arch, **kw),
        card.get("arch_kwargs", {}),
        weights,
        what=f"the {arch!r} architecture",
    )
    model_files.load_state(net, state, weights)
    return VisionController(net, card=card, device=device)
