"""The hyperparameters of one DeepReach run (``TrainConfig``), its named scales (``PRESETS``), and
reading them back from a trained tube's card (``config_of``)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from airsim.infra.errors import InputError
from airsim.infra.torch_device import check_device
from reachability.tube import Tube
from reachability.value_net import FORMS, Architecture, Form

RESUMABLE = ("iterations", "checkpoint_every")  # fields a resumed run may change


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of one DeepReach run; every field is recorded in the tube's card."""

    hidden: int = 256  # units per hidden layer (paper 512; 3 x 256 is the 2-core CPU default, README)
    layers: int = 3  # hidden layers
    form: Form = "exact"  # "exact": V = l + (t/T) s NN (no boundary loss); "vanilla": V = s NN
    omega0: float = 30.0  # SIREN frequency
    iterations: int = 2000  # Adam steps in all (pretraining + curriculum + full horizon)
    points: int = 8192  # collocation points (x, d, t) per step
    lr: float = 3e-4  # Adam learning rate (3 x 256 diverges at 1e-3; 3 x 128 trains best at 1e-3)
    lr_final_fraction: float = 0.1  # cosine decay of the learning rate to this fraction of `lr`
    pretrain_fraction: float = 0.05  # of the iterations at t = 0
    curriculum_fraction: float = 0.6  # of the remaining iterations over which t_max grows 0 -> T
    init_weight: float = 10.0  # lambda of L_init (vanilla form only)
    init_points_fraction: float = 0.1  # of each batch at t = 0 after pretraining (vanilla form only)
    focus_fraction: float = 0.0  # of each batch drawn from a pool by |residual| (0: uniform)
    focus_pool: int = 65536  # candidate points of that pool, redrawn uniformly and rescored ...
    focus_every: int = 25  # ... every this many steps
    focus_band_m: float = 1.0  # pool weight |r| exp(-|V| / band): the zero level set decides the tube
    # rollout supervision: L += w mean |V - V_rollout| on closed-loop values of the sampled policy
    supervise_points: int = 8192  # supervised points per step, beside the collocation points (0: off)
    supervise_weight: float = 1.0  # w
    supervise_pool: int = 131072  # trajectories simulated once (seeded), from uniform starts
    # collocation states reach past the domain, where the trajectories from its edges go (README):
    beyond_px_m: float = 0.0  # both sides of px (past |px| = X the aircraft has failed long since)
    beyond_py_m: float = 50.0  # past py_max only (the aircraft moves down the runway, v T = 50 m)
    beyond_theta_deg: float = 15.0  # both sides of theta (30 loses more accuracy inside than it gains)
    seed: int = 0  # weights and collocation points
    device: str = "cpu"  # "cpu", or "cuda" where one is present
    checkpoint_every: int = 500  # steps between checkpoints (with an output folder)
    # the condition box ((h0, h1), (c0, c1)) the network's condition input is normalised over; None: the
    # samples' condition range (a continuum's, reachability.condition_design), else the table's extremes
    condition_range: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        for name in (
            "hidden",
            "layers",
            "iterations",
            "points",
            "checkpoint_every",
            "focus_pool",
            "focus_every",
            "supervise_pool",
        ):
            if getattr(self, name) < 1:
                raise InputError(f"`{name}` must be >= 1; got {getattr(self, name)}.")
        if self.form not in FORMS:
            raise InputError(f"`form` must be one of {', '.join(FORMS)}; got {self.form!r}.")
        for name in (
            "pretrain_fraction",
            "curriculum_fraction",
            "init_points_fraction",
            "lr_final_fraction",
            "focus_fraction",
        ):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InputError(f"`{name}` must be in [0, 1]; got {v}.")
        if self.supervise_points < 0 or not self.supervise_weight >= 0:
            raise InputError(
                "`supervise_points` and `supervise_weight` must be >= 0; "
                f"got {self.supervise_points}, {self.supervise_weight}."
            )
        if not self.focus_band_m > 0:
            raise InputError(f"`focus_band_m` must be > 0; got {self.focus_band_m}.")
        if min(self.beyond) < 0:
            raise InputError(
                f"`beyond_px_m`, `beyond_py_m`, `beyond_theta_deg` must be >= 0; got {self.beyond}."
            )
        if not self.lr > 0 or self.init_weight < 0:
            raise InputError(f"`lr` must be > 0 and `init_weight` >= 0; got {self.lr}, {self.init_weight}.")
        check_device(self.device)

    @classmethod
    def preset(cls, name: str = "cpu", **changes: Any) -> TrainConfig:
        """The named scale ``name`` (``PRESETS``) with ``changes`` on top (a change of None keeps the preset's)."""
        if name not in PRESETS:
            raise InputError(f"`preset` must be one of {', '.join(PRESETS)}; got {name!r}.")
        return cls(**{**PRESETS[name], **{k: v for k, v in changes.items() if v is not None}})

    @property
    def beyond(self) -> tuple[float, float, float]:
        """How far collocation states reach past the domain: (px m, py m, theta deg)."""
        return (self.beyond_px_m, self.beyond_py_m, self.beyond_theta_deg)

    @property
    def architecture(self) -> Architecture:
        return Architecture(hidden=self.hidden, layers=self.layers, form=self.form, omega0=self.omega0)

    def t_max(self, step: int, horizon_s: float) -> float:
        """Largest time to go [s] sampled at ``step`` (0-based): 0 in pretraining, then the linear curriculum."""
        pre = round(self.pretrain_fraction * self.iterations)
        if step < pre:
            return 0.0
        ramp = self.curriculum_fraction * (self.iterations - pre)
        return horizon_s if ramp <= 0 else horizon_s * min(1.0, (step - pre + 1) / ramp)

    def lr_at(self, step: int) -> float:
        """Cosine decay from ``lr`` to ``lr_final_fraction * lr`` over the iterations."""
        c = 0.5 * (1 + np.cos(np.pi * min(step / max(self.iterations - 1, 1), 1.0)))
        return float(self.lr * (self.lr_final_fraction + (1 - self.lr_final_fraction) * c))


# Named scales of the NRT; every other field keeps TrainConfig's default.
PRESETS: dict[str, dict[str, Any]] = {
    "fast": {"hidden": 128, "iterations": 1000, "lr": 1e-3},  # the quickstart's: ~1 min on 2 cores
    "cpu": {},  # TrainConfig's defaults: 3 x 256, 2,000 steps, lr 3e-4; ~5 min on 2 cores
    # the paper's studies on a CPU, chosen by IoU against rollouts per CPU-minute (tools/bench/nrt_presets.py,
    # docs/paper-scale.md): within 0.003 of the best candidate's mean IoU at 0.4x its time; ~6 min on 2 cores
    "paper-cpu": {"hidden": 128, "iterations": 2000, "points": 16384, "supervise_points": 16384, "lr": 1e-3},
    "paper": {"hidden": 512, "iterations": 100_000, "points": 65536, "supervise_points": 65536, "lr": 2e-5},
}


def config_fields() -> list[str]:
    """Names of the ``TrainConfig`` fields (for CLIs and study files)."""
    return [f.name for f in fields(TrainConfig)]


def config_of(tube: Tube, **changes: Any) -> TrainConfig:
    """The ``TrainConfig`` a tube was trained with (its card), with ``changes`` that are not None.

    Fields newer than the tube take their defaults. A later tube to compare with this one
    (the pipeline's, the retrained controller's) is trained with it, so the two differ by
    the policy only.
    """
    saved = tube.card.get("training", {}).get("config")
    if not isinstance(saved, dict):
        raise InputError(
            "`tube` must carry its training config in card.json ('training.config'); this one does not."
        )
    known = set(config_fields())
    cfg = TrainConfig(**{k: v for k, v in saved.items() if k in known})
    return replace(cfg, **{k: v for k, v in changes.items() if v is not None})
