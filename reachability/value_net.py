"""The DeepReach value network: a sine-activation MLP (SIREN) of normalised state, time and condition.

Inputs, each mapped to about [-1, 1] (time to [0, 1])::

    z = ( px / X,  (py - py_mid) / py_half,  (theta - th_mid) / th_half,  t / T,  (p - p_mid) / p_half )

with ``p`` the condition parameters (sun_hour, cloud_cover) normalised over the tube's
condition table, or over the condition box of a continuum (``reachability.condition_design``). Hidden layers are ``h <- sin(omega0 (W h + b))`` with the SIREN
initialisation (first layer ``U(-1/n, 1/n)``, later ones ``U(-sqrt(6/n)/omega0, +)``); the last
layer is linear. Two forms of the value ``V(x, d, t)`` [m] (``t`` = time to go)::

    exact   (default)  V = l(x) + (t / T) * s * NN(z)     V(x, d, 0) = l(x) holds by construction
    vanilla            V = s * NN(z)                       the initial condition is a loss term

with ``l(x) = B - |px|`` and the value scale ``s = B`` [m]. The paper's network is 3 x 512; on a
2-core CPU a training step on 8,192 points with input gradients costs about 0.06 s at 3 x 128,
0.14 s at 3 x 256 and 0.5 s at 3 x 512, hence the CPU default 3 x 256 (README).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from airsim.infra.errors import InputError
from reachability.domain import ConditionTable, Domain

Form = Literal["exact", "vanilla"]
FORMS = ("exact", "vanilla")


@dataclass(frozen=True)
class Architecture:
    """Size and form of the value network."""

    hidden: int = 128  # units per hidden layer (paper: 512)
    layers: int = 3  # hidden layers (paper: 3)
    form: Form = "exact"  # "exact": V = l + (t/T) s NN; "vanilla": V = s NN
    omega0: float = 30.0  # SIREN frequency of the sine activations
    n_params: int = 2  # condition parameters per condition (sun_hour, cloud_cover)

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.layers < 1:
            raise InputError(f"`hidden` and `layers` must be >= 1; got {self.hidden}, {self.layers}.")
        if self.form not in FORMS:
            raise InputError(f"`form` must be one of {', '.join(FORMS)}; got {self.form!r}.")
        if not self.omega0 > 0:
            raise InputError(f"`omega0` must be > 0; got {self.omega0}.")

    @property
    def n_inputs(self) -> int:
        return 4 + self.n_params


@dataclass(frozen=True)
class Normalisation:
    """The affine maps of the inputs and the output scale: everything the network needs besides weights."""

    half_width_m: float  # B, in l(x) = B - |px|
    px_scale_m: float  # X
    py_mid_m: float
    py_half_m: float
    theta_mid_deg: float
    theta_half_deg: float
    horizon_s: float  # T
    param_mid: tuple[float, ...]
    param_half: tuple[float, ...]  # 1 where a parameter is the same in every condition
    value_scale_m: float  # s

    @classmethod
    def of(
        cls, domain: Domain, table: ConditionTable, box: Sequence[Sequence[float]] | None = None
    ) -> Normalisation:
        """The maps of ``domain``; the parameters over ``box`` ((lo, hi) per parameter), else the table's extremes."""
        lo, hi = table.params.astype(np.float64).min(0), table.params.astype(np.float64).max(0)
        if box is not None:
            b = np.asarray(box, np.float64)  # (k, 2)
            if b.shape != (len(lo), 2) or (b[:, 0] > lo + 1e-6).any() or (b[:, 1] < hi - 1e-6).any():
                raise InputError(
                    f"`box` must be (lo, hi) for each of {len(lo)} parameters and hold every condition of the "
                    f"table ({lo.tolist()} .. {hi.tolist()}); got {b.tolist()}."
                )
            lo, hi = b[:, 0], b[:, 1]
        half = np.where(hi - lo > 1e-6, (hi - lo) / 2, 1.0)
        (y0, y1), (t0, t1) = domain.py_range_m, domain.theta_range_deg
        return cls(
            half_width_m=domain.half_width_m,
            px_scale_m=domain.domain_half_width_m,
            py_mid_m=(y0 + y1) / 2,
            py_half_m=(y1 - y0) / 2,
            theta_mid_deg=(t0 + t1) / 2,
            theta_half_deg=(t1 - t0) / 2,
            horizon_s=domain.horizon_s,
            param_mid=tuple(float(v) for v in (lo + hi) / 2),
            param_half=tuple(float(v) for v in half),
            value_scale_m=domain.half_width_m,
        )

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["param_mid"], d["param_half"] = list(self.param_mid), list(self.param_half)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Normalisation:
        return cls(**{**d, "param_mid": tuple(d["param_mid"]), "param_half": tuple(d["param_half"])})


class SineLayer(nn.Module):
    """``y = sin(omega0 (W x + b))`` with SIREN initialisation."""

    def __init__(self, n_in: int, n_out: int, omega0: float, first: bool) -> None:
        super().__init__()
        self.omega0 = omega0
        self.linear = nn.Linear(n_in, n_out)
        bound = 1.0 / n_in if first else math.sqrt(6.0 / n_in) / omega0
        with torch.no_grad():
            self.linear.weight.uniform_(-bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sin(self.omega0 * self.linear(x))  # (B, n_out)


class ValueNet(nn.Module):
    """``V(x, d, t)`` [m] of raw states (B, 3) (px m, py m, theta deg), times to go (B,) [s], parameters (B, k)."""

    param_mid: torch.Tensor  # (k,) buffers, rebuilt from the normalisation (not in the state_dict)
    param_half: torch.Tensor  # (k,)

    def __init__(self, arch: Architecture, norm: Normalisation) -> None:
        super().__init__()
        if len(norm.param_mid) != arch.n_params:
            raise InputError(
                f"`n_params` must match the normalisation's {len(norm.param_mid)} parameters; got {arch.n_params}."
            )
        self.arch, self.norm = arch, norm
        sizes = [arch.n_inputs] + [arch.hidden] * arch.layers
        self.hidden = nn.Sequential(
            *[
                SineLayer(a, b, arch.omega0, first=i == 0)
                for i, (a, b) in enumerate(itertools.pairwise(sizes))
            ]
        )
        self.out = nn.Linear(arch.hidden, 1)
        with torch.no_grad():
            bound = math.sqrt(6.0 / arch.hidden) / arch.omega0
            self.out.weight.uniform_(-bound, bound)
        self.register_buffer("param_mid", torch.tensor(norm.param_mid), persistent=False)
        self.register_buffer("param_half", torch.tensor(norm.param_half), persistent=False)

    def inputs(self, states: torch.Tensor, t: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        """Normalised inputs z (B, 4 + k)."""
        n = self.norm
        cols = [
            states[:, 0:1] / n.px_scale_m,
            (states[:, 1:2] - n.py_mid_m) / n.py_half_m,
            (states[:, 2:3] - n.theta_mid_deg) / n.theta_half_deg,
            t[:, None] / n.horizon_s,
            (params - self.param_mid) / self.param_half,  # (B, k)
        ]
        return torch.cat(cols, dim=1)  # (B, 4 + k)

    def forward(self, states: torch.Tensor, t: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        z = self.inputs(states, t, params.to(states.dtype))  # (B, 4 + k)
        nn_out = self.out(self.hidden(z))[:, 0]  # (B,)
        s = self.norm.value_scale_m
        if self.arch.form == "exact":
            margin = self.norm.half_width_m - states[:, 0].abs()  # (B,) l(x) [m]
            return margin + (t / self.norm.horizon_s) * s * nn_out  # (B,)
        return s * nn_out  # (B,)
