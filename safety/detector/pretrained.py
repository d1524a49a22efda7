"""The pretrained detector's network: EfficientNet-Lite0 from ImageNet with a failure logit in place of its classes.

As the paper's detector (an ImageNet EfficientNet-B0 fine-tuned with cross-entropy and Adam), at a
CPU size: the whole camera frame area-resized to ``input_size`` (``detector_inputs``), standardised
as ImageNet's Lite0 inputs, through the stem and 16 MBConv blocks, pooled to 1280 features and one
linear logit. The stem and the first ``frozen_blocks`` blocks keep their ImageNet weights: training
computes their features once per image (``frozen_features``) and fits only the later blocks, the 1x1
head and the logit (``TrainableTail``), which is what makes fine-tuning fit a 2-core CPU (the CPU
recipe, ``DetectorTrainConfig.preset("effnet-lite0")``, freezes all 16 blocks: measured best). The frozen part
runs as an inference copy with each batch norm folded into its convolution, channels-last (``fused_frozen``):
2.2x faster on a 2-core CPU (9.3 -> 4.3 ms a 128 x 72 frame), equal to the modules' output within 1e-4.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_weights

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
        # (the frozen tensors' key, their fused_frozen copy): built on first use, rebuilt when the key moves
        self._fused: tuple[tuple[int, ...], nn.Module] | None = None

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
        return [p for m in self.frozen_modules() for p in m.parameters()]

    def frozen_modules(self) -> list[nn.Module]:
        """The stem's convolution and batch norm and the first ``frozen_blocks`` blocks, in order."""
        return [self.net._conv_stem, self.net._bn0, *self.net._blocks[: self.frozen_blocks]]

    def frozen_features(self, x: torch.Tensor) -> torch.Tensor:
        """uint8 inputs (N, 3, h, w) -> the output of the frozen part (N, c, h', w'), with ImageNet's batch-norm
        statistics, through its fused copy (rebuilt whenever a frozen weight or statistic changes)."""
        mods = self.frozen_modules()
        key = tuple(
            v for m in mods for t in (*m.parameters(), *m.buffers()) for v in (t.data_ptr(), t._version)
        )
        if self._fused is None or self._fused[0] != key:
            self._fused = (key, fused_frozen(self.net, self.frozen_blocks))
        with torch.no_grad():
            z = standardise(x).contiguous(memory_format=torch.channels_last)
            return self._fused[1](z).contiguous()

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
        for m in self.net.frozen_modules():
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


def _fold(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """A copy of ``conv`` with the (eval-mode) batch norm ``bn`` that follows it folded into its weight and bias."""
    assert bn.running_mean is not None and bn.running_var is not None  # ImageNet's statistics, always tracked
    out = copy.deepcopy(conv)
    out.weight, out.bias = fuse_conv_bn_weights(
        conv.weight, conv.bias, bn.running_mean, bn.running_var, bn.eps, bn.weight, bn.bias
    )
    for p in out.parameters():
        p.requires_grad_(False)
    return out


class _Stem(nn.Module):
    def __init__(self, conv: nn.Conv2d) -> None:
        super().__init__()
        self.conv = conv

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.relu6(self.conv(x))


FOLDS = (
    ("_expand_conv", "_bn0"),
    ("_depthwise_conv", "_bn1"),
    ("_project_conv", "_bn2"),
)  # an MBConv's pairs


@torch.inference_mode(False)
@torch.no_grad()
def fused_frozen(net: EfficientNetLite0, blocks: int) -> nn.Module:
    """An inference copy of the stem and the first ``blocks`` blocks: standardised channels-last inputs
    (N, 3, h, w) -> their features, each batch norm folded into the convolution before it (eval statistics)."""
    mods: list[nn.Module] = [_Stem(_fold(net._conv_stem, net._bn0))]
    for blk in net._blocks[:blocks]:
        b = copy.deepcopy(blk)
        for conv, bn in FOLDS[0 if bool(blk.expands) else 1 :]:
            setattr(b, conv, _fold(getattr(blk, conv), getattr(blk, bn)))
            setattr(b, bn, nn.Identity())
        mods.append(b)
    out = nn.Sequential(*mods).eval()
    return out.to(memory_format=torch.channels_last)  # type: ignore[call-overload]  # torch's stubs lack it
