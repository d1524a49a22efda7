"""The pretrained detector's network: EfficientNet-Lite0 from ImageNet with a failure logit in place of its classes.

As the paper's detector (an ImageNet EfficientNet-B0 fine-tuned with cross-entropy and Adam), at a
CPU size: the whole camera frame area-resized to ``input_size`` (``detector_inputs``), standardised
as ImageNet's Lite0 inputs, through the stem and 16 MBConv blocks, pooled to 1280 features and one
linear logit. The stem and the first ``frozen_blocks`` blocks keep their ImageNet weights: training
computes their features once per image (``frozen_features``) and fits only the later blocks, the 1x1
head and the logit (``TrainableTail``), which is what makes fine-tuning fit a 2-core CPU (the CPU
recipe, ``DetectorTrainConfig.preset("effnet-lite0")``, freezes all 16 blocks: measured best).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from airsim.infra.errors import InputError
from safety.detector.efficientnet_lite import EfficientNetLite0, pretrained, standardise

ARCH = "effnet-lite0"
BLOCKS = 16


class PretrainedDetectorNet(nn.Module):
    """uint8 inputs (N, 3, h, w) -> failure logits (N,) through EfficientNet-Lite0."""

    arch = ARCH

    def __init__(self, input_size: Sequence[int] = (160, 96), frozen_blocks: int = 0) -> None:
        super().__init__()
        if not 0 <= int(frozen_blocks) <= BLOCKS:
            raise InputError(f"`frozen_blocks` must be in [0, {BLOCKS}]; got {frozen_blocks}.")
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.frozen_blocks = int(frozen_blocks)
        self.arch_kwargs: dict[str, Any] = {
            "input_size": list(self.input_size),
            "frozen_blocks": self.frozen_blocks,
        }
        self.net = EfficientNetLite0(classes=1)

    @classmethod
    def from_imagenet(cls, input_size: Sequence[int], frozen_blocks: int) -> PretrainedDetectorNet:
        """The network with the ``[pretrained]`` extra's ImageNet weights (its 1000-class layer dropped), the stem
        and first ``frozen_blocks`` blocks frozen."""
        out = cls(input_size, frozen_blocks)
        imagenet = pretrained()
        imagenet._fc = out.net._fc  # the failure logit, freshly initialised
        out.net = imagenet
        for p in out.frozen_parameters():
            p.requires_grad_(False)
        return out

    def frozen_parameters(self) -> list[nn.Parameter]:
        """The stem's and the first ``frozen_blocks`` blocks' parameters."""
        mods = [self.net._conv_stem, self.net._bn0, *self.net._blocks[: self.frozen_blocks]]
        return [p for m in mods for p in m.parameters()]

    def frozen_features(self, x: torch.Tensor) -> torch.Tensor:
        """uint8 inputs (N, 3, h, w) -> the output of the frozen part (N, c, h', w')."""
        return self.net.run_blocks(self.net.stem(standardise(x)), 0, self.frozen_blocks)

    def tail(self, z: torch.Tensor) -> torch.Tensor:
        """Frozen features (N, c, h', w') -> failure logits (N,): the later blocks, the head and the logit."""
        return self.net._fc(self.net.pooled(self.net.run_blocks(z, self.frozen_blocks))).squeeze(-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.tail(self.frozen_features(x))  # (N,)


class TrainableTail(nn.Module):
    """The part training fits, as a module of cached frozen features: (N, c, h', w') -> logits (N,)."""

    def __init__(self, net: PretrainedDetectorNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net.tail(z)

    def train(self, mode: bool = True) -> TrainableTail:
        """Train mode for the later blocks only: the frozen part's batch norms keep ImageNet's statistics."""
        super().train(mode)
        for m in (
            self.net.net._conv_stem,
            self.net.net._bn0,
            *self.net.net._blocks[: self.net.frozen_blocks],
        ):
            m.eval()
        return self


@torch.inference_mode()
def cache_features(net: PretrainedDetectorNet, inputs: np.ndarray, batch: int = 128) -> torch.Tensor:
    """The frozen part's features (N, c, h', w') float32 of detector inputs (N, 3, h, w) uint8, batch by batch."""
    net.eval()
    parts = [
        net.frozen_features(torch.from_numpy(np.ascontiguousarray(inputs[i : i + batch])))
        for i in range(0, len(inputs), batch)
    ]
    return torch.cat(parts).contiguous()
