"""The detector's network: a compact CNN from a camera frame to the failure logit, and the frame's preprocessing.

Input: the whole camera frame, colour kept (night and haze are what the detector must
notice, so brightness is not normalised away as TaxiNet's crop is), area-resized to
90 x 50 (a quarter of the 360 x 200 capture, the resize's fast integer path) and scaled to
[0, 1], then standardised as ``4 (x - 0.5)``. Network: four strided 3x3 convolutions (8, 16,
32, 32 channels, ReLU) down to 32 x 4 x 6, then 768 -> 64 -> 1. Sized so that detector and
VBC together keep 0.8x of the VBC's control rate: about 0.3 ms per frame on one CPU core,
against 0.7 ms for a 128 x 64 input with twice the channels.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from airsim.infra.errors import InputError

INPUT_SIZE = (90, 50)  # (width, height) of the resized frame


def detector_inputs(images: np.ndarray, size: tuple[int, int] = INPUT_SIZE) -> np.ndarray:
    """Camera images (N, H, W, 3) uint8 -> detector inputs (N, 3, h, w) uint8 (area-resized to ``size`` = (w, h))."""
    imgs = np.asarray(images)
    if imgs.ndim != 4 or imgs.shape[-1] != 3 or imgs.dtype != np.uint8:
        raise InputError(f"`images` must be (N, H, W, 3) uint8; got shape {imgs.shape}, dtype {imgs.dtype}.")
    w, h = size
    out = np.empty((len(imgs), 3, h, w), np.uint8)
    for i, im in enumerate(imgs):
        out[i] = (
            im if im.shape[:2] == (h, w) else cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA)
        ).transpose(2, 0, 1)
    return out


class DetectorNet(nn.Module):
    """The detector's network: uint8 inputs (N, 3, 50, 90) -> failure logits (N,)."""

    arch = "compact"

    def __init__(
        self,
        channels: Sequence[int] = (8, 16, 32, 32),
        hidden: int = 64,
        input_size: Sequence[int] = INPUT_SIZE,
    ) -> None:
        super().__init__()
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.arch_kwargs: dict[str, Any] = {"channels": [int(c) for c in channels], "hidden": int(hidden)}
        if self.input_size != INPUT_SIZE:  # cards of the default size stay as they were
            self.arch_kwargs["input_size"] = list(self.input_size)
        layers: list[nn.Module] = []
        c_in = 3
        for c in channels:  # (N, c_in, h, w) -> (N, c, ceil(h/2), ceil(w/2))
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.ReLU()]
            c_in = c
        w, h = self.input_size
        for _ in channels:
            w, h = (w + 1) // 2, (h + 1) // 2
        flat = c_in * h * w  # 32 * 4 * 6 = 768
        self.body = nn.Sequential(
            *layers, nn.Flatten(), nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, 1)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # pixels to about zero mean and unit spread: without it, small data and few epochs stall
        z = (x.float() / 255.0 - 0.5) * 4.0 if x.dtype == torch.uint8 else x
        return self.body(z).squeeze(-1)  # (N,)


def architecture(name: str) -> type[nn.Module]:
    """The detector network class of a card's ``arch``: ``compact`` (``DetectorNet``) or ``effnet-lite0``."""
    from safety.detector.pretrained import PretrainedDetectorNet

    found: dict[str, type[nn.Module]] = {c.arch: c for c in (DetectorNet, PretrainedDetectorNet)}
    if name not in found:
        raise InputError(f"`arch` must be one of {', '.join(found)}; got {name!r}.")
    return found[name]
