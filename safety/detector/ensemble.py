"""Ensemble variance (one of the paper's baselines): disagreement among independently trained controllers.

``n`` controllers of one architecture are trained on the same data with different seeds (the
seed sets the initial weights, the validation split and the batch order). The score of an
input is the variance across members of their outputs, in units of the training targets'
spread, averaged over the two outputs::

    score(x) = 1/2 sum_o Var_m[y_m,o(x)] / s_o^2,     s_o = mean_m out_std_m,o

with ``y_m`` the de-normalised (CTE [m], HE [deg]) of member ``m``, ``Var_m`` the population
variance (``ddof = 0``) and ``out_std_m`` the targets' standard deviation member ``m`` was
normalised with. This is the variance of the normalised outputs, with one normalisation
shared by all members (each member's own ``out_mean``, ``out_std`` come from its own split and
differ slightly, so raw normalised outputs would disagree even where the predictions agree).
A score of 0.25 means the members scatter by half a target standard deviation.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from airsim.infra.errors import InputError, MissingInput
from airsim.infra.model_files import claim_pair
from airsim.infra.outputs import OutputRefused, claim_output, overwrite_hint
from airsim.infra.provenance import read_json, write_json_atomic
from airsim.taxinet.joint_training import train_together
from airsim.taxinet.networks import TaxiNetwork
from airsim.taxinet.recipe import recipe
from airsim.taxinet.storage import SCHEMA as CONTROLLER_SCHEMA
from airsim.taxinet.storage import load, save
from airsim.taxinet.training import features_of, train

SCHEMA = "safety-ensemble/1"
CARD = "ensemble.json"


def train_ensemble(
    inputs: np.ndarray,
    targets: np.ndarray,
    n: int = 5,
    arch: str = "cnn",
    seeds: Sequence[int] | None = None,
    epochs: int | None = None,
    batch_size: int | None = None,
    lr: float | None = None,
    *,
    threads: int | None = None,
    progress: bool = False,
    together: bool = True,
    workers: int = 0,
) -> list[TaxiNetwork]:
    """``n`` controllers trained with ``airsim.taxinet.train`` on the same data, one per seed (default ``0..n-1``).

    ``inputs`` are images (N, H, W, 3) uint8 or ``arch`` features, ``targets`` (N, 2) (CTE [m],
    HE [deg]); unset ``epochs``, ``batch_size``, ``lr`` take the architecture's recipe defaults.
    ``workers`` > 1 trains one member per process on one thread each (each member bit for bit
    ``train(..., threads=1)``); else ``together`` trains them side by side in this process
    (``airsim.taxinet.joint_training``), equal to one after another up to rounding.
    """
    if n < 1:
        raise InputError(f"`n` must be >= 1; got {n}.")
    seeds = list(range(n)) if seeds is None else [int(s) for s in seeds]
    if len(seeds) != n or len(set(seeds)) != n:
        raise InputError(f"`seeds` must be {n} distinct integers, one per member; got {seeds}.")
    feats = features_of(inputs, arch)  # (N, *feature_shape), computed once for all members
    cfgs = [recipe(arch, seed=seed, epochs=epochs, batch_size=batch_size, lr=lr) for seed in seeds]
    if workers > 1:  # a member per process, one torch thread each: small networks train fastest so
        return _on_workers(feats, targets, cfgs, workers)
    if together:  # one vmapped step for all members: the same recipe and seeds
        return [
            model for model, _ in train_together(feats, targets, cfgs, threads=threads, progress=progress)
        ]
    return [train(feats, targets, **asdict(c), threads=threads, progress=progress)[0] for c in cfgs]


def _train_member(item: tuple[int, np.ndarray, np.ndarray, dict[str, Any]]) -> tuple[int, TaxiNetwork]:
    """A pool worker's member: ``train`` on one torch thread."""
    i, feats, targets, cfg = item
    return i, train(feats, targets, **cfg, threads=1, progress=False)[0]


def _on_workers(feats: np.ndarray, targets: np.ndarray, cfgs: list[Any], workers: int) -> list[TaxiNetwork]:
    from airsim.infra.executors import make_executor

    found: dict[int, TaxiNetwork] = {}
    items = [(i, feats, targets, asdict(c)) for i, c in enumerate(cfgs)]
    make_executor("local", workers=min(workers, len(items))).run(
        _train_member, items, lambda item, r: found.__setitem__(*r)
    )
    return [found[i] for i in range(len(cfgs))]


def member_names(n: int) -> list[str]:
    """The file stems of an ensemble's ``n`` members: ``member_0`` ... ``member_{n-1}``."""
    return [f"member_{i}" for i in range(n)]


def claim_ensemble(
    directory: str | Path, n: int, *, overwrite: bool = False, option: str = "directory"
) -> Path:
    """Check that an ensemble of ``n`` members may be saved in ``directory``; returns it resolved. Writes nothing.

    The output rule (``airsim.infra.outputs``): a new or empty folder, or one holding only an ensemble's
    files; an ensemble already there is replaced only with ``overwrite``, and a file that is not
    one of its saved members or its card never.
    """
    d = claim_output(
        directory, "safety-ensemble", option=option, allowed=("member_*.pt", "member_*.json", CARD)
    )
    card = d / CARD
    if card.exists():
        try:
            found = json.loads(card.read_bytes()).get("schema") if card.is_file() else None
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            found = None
        if found != SCHEMA:
            raise OutputRefused(
                f"`{option}` {directory} holds a {CARD} that is not a saved ensemble's card; it is kept "
                f"(choose another {option})."
            )
        if not overwrite:
            raise OutputRefused(
                f"`{option}` {directory} already holds an ensemble; pass {overwrite_hint(option)} to replace it, "
                f"or choose another {option} (nothing was written)."
            )
    for name in member_names(n):
        claim_pair(d / name, overwrite=overwrite, option=option, schema=CONTROLLER_SCHEMA)
    return d


class Ensemble:
    """Controllers of one architecture whose disagreement, ``variance(inputs) -> (N,)``, flags unfamiliar images."""

    def __init__(
        self,
        members: Sequence[TaxiNetwork],
        card: dict[str, Any] | None = None,
        batch_size: int = 512,
    ) -> None:
        if len(members) < 2:
            raise InputError(f"`members` must hold at least 2 networks to disagree; got {len(members)}.")
        kinds = {(m.arch, json.dumps(m.arch_kwargs, sort_keys=True)) for m in members}
        if len(kinds) != 1:
            raise InputError(
                f"`members` must share one architecture and its arguments; got {sorted(k[0] for k in kinds)}."
            )
        if batch_size < 1:
            raise InputError(f"`batch_size` must be >= 1; got {batch_size}.")
        self.members = [m.cpu().eval() for m in members]
        self.arch = members[0].arch
        self.card = dict(card or {})
        self.batch_size = batch_size
        stds = torch.stack([m.out_std for m in self.members]).double()  # (M, 2)
        self.scale = stds.mean(dim=0).numpy()  # (2,) s_o [m, deg]

    def __len__(self) -> int:
        return len(self.members)

    @torch.inference_mode()
    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """Every member's (CTE [m], HE [deg]) (M, N, 2) of images (N, H, W, 3) uint8 or features."""
        feats = features_of(inputs, self.arch)  # (N, *feature_shape)
        out = np.empty((len(self.members), len(feats), 2), np.float64)
        for i in range(0, len(feats), self.batch_size):
            x = torch.from_numpy(np.ascontiguousarray(feats[i : i + self.batch_size]))  # (B, *feature_shape)
            for m, net in enumerate(self.members):
                out[m, i : i + self.batch_size] = net(x).double().numpy()  # (B, 2)
        return out

    def estimate(self, inputs: np.ndarray) -> np.ndarray:
        """The members' mean (CTE [m], HE [deg]) (N, 2)."""
        return self.predict(inputs).mean(axis=0)

    def variance(self, inputs: np.ndarray) -> np.ndarray:
        """Score (N,): ``mean_o Var_m[y_m,o] / s_o^2``, the members' variance in normalised units."""
        y = self.predict(inputs)  # (M, N, 2)
        return (y.var(axis=0) / self.scale**2).mean(axis=1)  # (N, 2) -> (N,)

    def save(self, directory: str | Path, *, overwrite: bool = False) -> Path:
        """Write each member as ``member_I.pt``/``.json`` and the ensemble's card ``ensemble.json``; returns the card.

        An ensemble already in ``directory`` is replaced only with ``overwrite`` (``claim_ensemble``).
        """
        d = claim_ensemble(directory, len(self.members), overwrite=overwrite)
        d.mkdir(parents=True, exist_ok=True)
        names = member_names(len(self.members))
        for name, net in zip(names, self.members, strict=True):
            save(net, d / name, overwrite=overwrite)
        card = {
            **self.card,
            "schema": SCHEMA,
            "arch": self.arch,
            "members": names,
            "score": "mean over (CTE, HE) of Var_m[y_m] / (mean_m out_std_m)^2, ddof=0",
        }
        path = d / CARD
        write_json_atomic(path, card)
        return path

    @classmethod
    def load(cls, directory: str | Path, batch_size: int = 512) -> Ensemble:
        """The ensemble saved in ``directory`` by ``save``."""
        path = Path(directory) / CARD
        if not path.is_file():
            raise MissingInput(f"`directory` must hold a saved ensemble; {path} is missing.")
        card = read_json(path, "ensemble card")
        if card.get("schema") != SCHEMA:
            raise InputError(f"`schema` of {path} must be {SCHEMA!r}; got {card.get('schema')!r}.")
        members = [load(Path(directory) / name).model for name in card["members"]]
        extra = {k: v for k, v in card.items() if k not in ("schema", "arch", "members", "score")}
        return cls(members, card=extra, batch_size=batch_size)
