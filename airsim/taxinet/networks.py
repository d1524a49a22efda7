"""Controller networks: image features -> (CTE [m], HE [deg]); one registry record per architecture.

Each network standardises its input, ``(x - in_mean) / in_std`` (two scalars, fitted on the
training features: a low-contrast camera gives features of small spread, which otherwise
leave the small networks stuck at the mean), predicts normalised outputs ``z`` and returns
``y = z * out_std + out_mean``. The four constants are buffers, so a ``state_dict`` alone
restores a network that answers in metres and degrees; a network saved before the input
scalars existed loads with (0, 1).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from airsim.infra.errors import InputError
from airsim.taxinet import preprocess

OUTPUTS = ("cte_m", "he_deg")  # what every network predicts, in this order


class TaxiNetwork(nn.Module):
    """Base: ``forward(x) = body(x) * out_std + out_mean``; ``arch`` and ``arch_kwargs`` rebuild it."""

    arch: str = ""
    body: nn.Module
    out_mean: torch.Tensor  # (2,) buffer [m, deg]
    out_std: torch.Tensor  # (2,) buffer [m, deg]
    in_mean: torch.Tensor  # (1,) buffer, of the input features
    in_std: torch.Tensor  # (1,) buffer
    arch_kwargs: dict[str, object]

    def __init__(self, out_mean: Sequence[float] = (0.0, 0.0), out_std: Sequence[float] = (1.0, 1.0)) -> None:
        super().__init__()
        self.register_buffer("out_mean", torch.as_tensor(out_mean, dtype=torch.float32).reshape(2))
        self.register_buffer("out_std", torch.as_tensor(out_std, dtype=torch.float32).reshape(2))
        self.register_buffer("in_mean", torch.zeros(1))
        self.register_buffer("in_std", torch.ones(1))
        self.arch_kwargs = {}

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: object, **kwargs: object) -> None:  # type: ignore[override]
        for name, default in (("in_mean", 0.0), ("in_std", 1.0)):  # saved before input standardisation
            state_dict.setdefault(prefix + name, torch.full((1,), default))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)  # type: ignore[arg-type]

    def set_input_normalisation(self, mean: float, std: float) -> None:
        """Set the input standardisation: the body sees ``(x - mean) / std``."""
        self.in_mean.fill_(float(mean))
        self.in_std.fill_(float(std))

    def set_output_normalisation(self, mean: Sequence[float], std: Sequence[float]) -> None:
        """Set the output scale: ``y = z * std + mean`` (units of CTE [m] and HE [deg])."""
        self.out_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.out_std.copy_(torch.as_tensor(std, dtype=torch.float32))

    def normalised(self, x: torch.Tensor) -> torch.Tensor:
        """The raw output ``z`` (N, 2) before de-normalisation (what training fits)."""
        return self.body((x - self.in_mean) / self.in_std)  # type: ignore[no-any-return]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.normalised(x) * self.out_std + self.out_mean  # (N, 2)


class TinyTaxiNet(TaxiNetwork):
    """The paper's TinyTaxiNet: MLP 128 -> 16 -> 8 -> 8 -> 2 with ReLU, on ``preprocess.tiny_features``."""

    arch = "tiny"

    def __init__(self, out_mean: Sequence[float] = (0.0, 0.0), out_std: Sequence[float] = (1.0, 1.0)) -> None:
        super().__init__(out_mean, out_std)
        self.body = nn.Sequential(
            nn.Linear(preprocess.TINY_FEATURES, 16),  # (N, 128) -> (N, 16)
            nn.ReLU(),
            nn.Linear(16, 8),
            nn.ReLU(),
            nn.Linear(8, 8),
            nn.ReLU(),
            nn.Linear(8, 2),  # (N, 2)
        )


class TaxiNetCNN(TaxiNetwork):
    """The default TaxiNet: a small CNN on the averaged 8 x 16 image (``preprocess.taxinet_features``).

    Two 3x3 convs at full resolution, a 2x2 max-pool, a third 3x3 conv, then an MLP head:
    (N, 1, 8, 16) -> (N, c0, 8, 16) -> (N, c1, 4, 8) -> (N, c2, 4, 8) -> (N, hidden) -> (N, 2).
    """

    arch = "taxinet"

    def __init__(
        self,
        out_mean: Sequence[float] = (0.0, 0.0),
        out_std: Sequence[float] = (1.0, 1.0),
        channels: Sequence[int] = (16, 32, 32),
        hidden: int = 64,
    ) -> None:
        super().__init__(out_mean, out_std)
        c0, c1, c2 = (int(c) for c in channels)
        self.arch_kwargs = {"channels": [c0, c1, c2], "hidden": int(hidden)}
        h, w = preprocess.TAXINET_SHAPE
        self.body = nn.Sequential(
            nn.Conv2d(1, c0, 3, padding=1),  # (N, c0, 8, 16)
            nn.ReLU(),
            nn.Conv2d(c0, c1, 3, padding=1),  # (N, c1, 8, 16)
            nn.ReLU(),
            nn.MaxPool2d(2),  # (N, c1, 4, 8)
            nn.Conv2d(c1, c2, 3, padding=1),  # (N, c2, 4, 8)
            nn.ReLU(),
            nn.Flatten(),  # (N, c2 * 32)
            nn.Linear(c2 * (h // 2) * (w // 2), int(hidden)),
            nn.ReLU(),
            nn.Linear(int(hidden), 2),  # (N, 2)
        )


class TaxiCNN(TaxiNetwork):
    """A small CNN on the 64 x 128 grayscale crop (``preprocess.cnn_features``): 4 strided convs and an MLP head."""

    arch = "cnn"

    def __init__(
        self,
        out_mean: Sequence[float] = (0.0, 0.0),
        out_std: Sequence[float] = (1.0, 1.0),
        channels: Sequence[int] = (8, 16, 32, 32),
        hidden: int = 64,
    ) -> None:
        super().__init__(out_mean, out_std)
        self.arch_kwargs = {"channels": [int(c) for c in channels], "hidden": int(hidden)}
        layers: list[nn.Module] = []
        c_in = 1
        for i, c in enumerate(channels):  # each conv halves H and W: (N, c_in, h, w) -> (N, c, h/2, w/2)
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(c_in, c, k, stride=2, padding=k // 2), nn.ReLU()]
            c_in = c
        w, h = preprocess.CNN_SIZE
        flat = c_in * (h >> len(channels)) * (w >> len(channels))  # 32 * 4 * 8 = 1024
        self.body = nn.Sequential(
            *layers,
            nn.Flatten(),  # (N, flat)
            nn.Linear(flat, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 2),  # (N, 2)
        )


@dataclass(frozen=True)
class Architecture:
    """A registered network: how to build it and how to turn camera images into its input."""

    name: str
    make: Callable[..., TaxiNetwork]
    features: Callable[[np.ndarray], np.ndarray]  # (N, H, W, 3) uint8 -> network input (N, ...)
    feature_shape: tuple[int, ...]  # per-sample input shape
    description: str
    # training defaults: epochs, batch_size, lr (and schedule); see docs/controller.md for how they were chosen
    training: dict[str, float | int | str] = field(default_factory=dict)


ARCHITECTURES: dict[str, Architecture] = {
    a.name: a
    for a in (
        Architecture(
            "tiny",
            TinyTaxiNet,
            preprocess.tiny_features,
            (preprocess.TINY_FEATURES,),
            "TinyTaxiNet MLP 128-16-8-8-2 on 8x16 brightest-block features",
            {"epochs": 400, "batch_size": 256, "lr": 3e-3},  # 3.8 m / 7.9 deg in ~4 s
        ),
        Architecture(
            "taxinet",
            TaxiNetCNN,
            preprocess.taxinet_features,
            (1, *preprocess.TAXINET_SHAPE),
            "small CNN (3 convs, MLP head) on the 8x16 averaged image of TinyTaxiNet",
            {"epochs": 60, "batch_size": 128, "lr": 5e-3, "schedule": "cosine"},
        ),
        Architecture(
            "cnn",
            TaxiCNN,
            preprocess.cnn_features,
            (1, preprocess.CNN_SIZE[1], preprocess.CNN_SIZE[0]),
            "4-layer strided CNN on the 64x128 grayscale crop",
            {"epochs": 20, "batch_size": 64, "lr": 1e-3},  # 1.5 m / 3.3 deg in ~60 s
        ),
    )
}


def architecture(name: str) -> Architecture:
    """The registered architecture ``name``; an unknown name lists the valid ones."""
    if name not in ARCHITECTURES:
        raise InputError(f"`arch` must be one of {', '.join(ARCHITECTURES)}; got {name!r}.")
    return ARCHITECTURES[name]


def build(name: str, **kwargs: object) -> TaxiNetwork:
    """A freshly initialised network of architecture ``name`` (seed torch beforehand for repeatability)."""
    return architecture(name).make(**kwargs)
