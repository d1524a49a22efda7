"""Training the detector: Adam on binary cross-entropy over detector inputs, with optional augmentation and soft labels.

Two architectures (``arch``): the compact CNN, trained from scratch (~1 min on 8k images on a 2-core
CPU; the default), and ``effnet-lite0``, fine-tuned from ImageNet (the ``[pretrained]`` extra): its
frozen part's features are computed once and only the later blocks trained (``PRETRAINED`` is the
recipe measured for a 2-core CPU).
"""

from __future__ import annotations

import time
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from torch import nn

from airsim.infra.errors import InputError
from airsim.infra.torch_device import check_device, resolve_device
from safety.detector.model import FailureDetector
from safety.detector.network import INPUT_SIZE, DetectorNet
from safety.detector.pretrained import ARCH as PRETRAINED_ARCH
from safety.detector.pretrained import BLOCKS, PretrainedDetectorNet, TrainableTail, cache_features


class DetectorTrainConfig(BaseModel):
    """How the detector network is trained: Adam on binary cross-entropy; sizes for a 2-core CPU."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    arch: Literal["compact", "effnet-lite0"] = Field(
        "compact",
        description='"compact": the small CNN from scratch; "effnet-lite0": EfficientNet-Lite0 fine-tuned from '
        "ImageNet (the [pretrained] extra; PRETRAINED is its CPU recipe)",
    )
    frozen_blocks: int = Field(
        0,
        description="effnet-lite0: the stem and this many first MBConv blocks (of 16) kept at ImageNet's weights, "
        "their features computed once",
    )
    epochs: int = Field(8, description="passes over the training split")
    batch_size: int = Field(64, description="images per Adam step")
    lr: float = Field(1e-3, description="Adam's learning rate")
    seed: int = Field(
        0, description="seed of the validation cut, the initial weights, the batch order, augmentation"
    )
    val_fraction: float = Field(
        0.1, description="share of the training images held out for validation accuracy"
    )
    channels: tuple[int, ...] = Field((8, 16, 32, 32), description="channels of the strided 3x3 convolutions")
    hidden: int = Field(64, description="width of the hidden fully connected layer")
    input_size: tuple[int, int] = Field(INPUT_SIZE, description="(width, height) frames are resized to")
    augment: bool = Field(
        False,
        description="per-image exposure gain in [1/1.5, 1.5], sensor noise up to 4 levels and shifts of up "
        "to 2 px, drawn per batch",
    )
    soft_label_m: float = Field(
        0.0,
        description="targets sigmoid(-V / soft_label_m) from the tube value V [m] instead of hard 0/1, so "
        "states at the tube's boundary weigh as the uncertain cases they are (0: hard labels)",
    )
    device: str = Field(
        "cpu", description='"cpu", or "cuda[:i]" where one is present; the saved detector is on the CPU'
    )

    @model_validator(mode="after")
    def _check(self) -> DetectorTrainConfig:
        """One-line refusals naming the field (validation only: nothing is filled in)."""
        check_device(self.device)
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise InputError(f"`{name}` must be >= 1; got {getattr(self, name)}.")
        if not self.lr > 0:
            raise InputError(f"`lr` must be > 0; got {self.lr}.")
        if not 0.0 <= self.val_fraction < 1.0:
            raise InputError(f"`val_fraction` must be in [0, 1); got {self.val_fraction}.")
        if self.soft_label_m < 0:
            raise InputError(f"`soft_label_m` must be >= 0 (metres of V); got {self.soft_label_m}.")
        if not 0 <= self.frozen_blocks <= BLOCKS:
            raise InputError(f"`frozen_blocks` must be in [0, {BLOCKS}]; got {self.frozen_blocks}.")
        if self.arch == PRETRAINED_ARCH and self.augment:
            raise InputError(
                "`augment` must be false for arch effnet-lite0 (its features are cached); got true."
            )
        if min(self.input_size) < 16 or not self.channels or min(self.channels) < 1:
            raise InputError(
                f"`input_size` must be at least 16 x 16 and `channels` positive; got {self.input_size}, {self.channels}."
            )
        return self

    @classmethod
    def preset(cls, arch: str = "compact", **changes: Any) -> DetectorTrainConfig:
        """The recipe of ``arch`` (``PRESETS``) with ``changes`` on top (a change of None keeps the recipe's)."""
        if arch not in PRESETS:
            raise InputError(f"`arch` must be one of {', '.join(PRESETS)}; got {arch!r}.")
        return cls(**{**PRESETS[arch], **{k: v for k, v in changes.items() if v is not None}})


PRESETS: dict[str, dict[str, Any]] = {
    "compact": {},  # the field defaults
    # measured on a 2-core CPU (docs/pretrained_detector.md): 128 x 72 inputs (the frame's aspect), the stem and
    # all 16 blocks frozen, the 1x1 head (320 -> 1280) and the logit trained: fewer frozen blocks fitted the training
    # conditions and lost the evening (AUROC 0.50 with 10 frozen, 0.68 with 13, 0.79 with 16)
    "effnet-lite0": {"arch": "effnet-lite0", "input_size": (128, 72), "frozen_blocks": 16, "lr": 1e-3},
}


def soft_targets(values: np.ndarray, tau_m: float) -> np.ndarray:
    """``sigmoid(-V / tau)`` (N,): 1 deep in the tube, 0 far outside it, 0.5 on its boundary V = 0."""
    return 1.0 / (1.0 + np.exp(np.clip(np.asarray(values, np.float64) / tau_m, -50.0, 50.0)))


def augment_batch(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """A uint8 batch (B, 3, h, w) as floats in [0, 255] under a random exposure gain, noise and shift."""
    b = len(x)
    z = x.float()
    gain = torch.exp((torch.rand(b, 1, 1, 1, generator=gen) * 2 - 1) * np.log(1.5))  # [1/1.5, 1.5]
    z = z * gain + torch.randn(z.shape, generator=gen) * (torch.rand(b, 1, 1, 1, generator=gen) * 4.0)
    dx, dy = (int(v) for v in torch.randint(-2, 3, (2,), generator=gen))
    z = torch.roll(z, shifts=(dy, dx), dims=(2, 3))  # one shift per batch: cheap, and wraps only 2 px
    return z.clamp(0.0, 255.0)


def _network_and_inputs(
    x_all: np.ndarray, cfg: DetectorTrainConfig, progress: bool, features: torch.Tensor | None = None
) -> tuple[nn.Module, nn.Module, torch.Tensor]:
    """(the detector's network, the module training fits, its inputs): the compact CNN on the uint8 inputs, or
    EfficientNet-Lite0's trainable tail on the frozen part's cached features (``features`` when given)."""
    if cfg.arch == PRETRAINED_ARCH:
        net = PretrainedDetectorNet.from_imagenet(cfg.input_size, cfg.frozen_blocks)
        if features is not None:
            if len(features) != len(x_all):
                raise InputError(
                    f"`features` must hold one row per input ({len(x_all)}); got {len(features)}."
                )
            return net, TrainableTail(net), features
        if progress:
            print(f"caching the frozen features of {len(x_all)} inputs ({cfg.frozen_blocks} blocks)")
        return net, TrainableTail(net), cache_features(net, x_all)  # (N, c, h', w') float32
    if features is not None:
        raise InputError(f"`features` are the frozen part's of arch {PRETRAINED_ARCH}; got arch {cfg.arch}.")
    model = DetectorNet(cfg.channels, cfg.hidden, cfg.input_size)
    return model, model, torch.from_numpy(np.ascontiguousarray(x_all))  # (N, 3, h, w) uint8, no copy


def _targets(
    labels: np.ndarray, cfg: DetectorTrainConfig, values: np.ndarray | None, targets: np.ndarray | None
) -> np.ndarray:
    """What the network fits (N,): given ``targets``, else the soft labels of the tube ``values``, else the labels."""
    if cfg.soft_label_m > 0 and (values is None or np.shape(values) != labels.shape):
        raise InputError(
            f"`soft_label_m` = {cfg.soft_label_m} needs the tube `values` ({len(labels)},); got none."
        )
    if targets is not None:
        t = np.asarray(targets, np.float64)
        if t.shape != labels.shape or not np.all((t >= 0) & (t <= 1)):
            raise InputError(f"`targets` must be ({len(labels)},) in [0, 1]; got shape {t.shape}.")
        return t
    if cfg.soft_label_m > 0:
        return soft_targets(np.asarray(values), cfg.soft_label_m)
    return labels.astype(np.float64)


def train_detector(
    inputs: np.ndarray,
    labels: np.ndarray,
    config: DetectorTrainConfig = DetectorTrainConfig(),
    *,
    values: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    features: torch.Tensor | None = None,
    progress: bool = True,
) -> tuple[FailureDetector, dict[str, Any]]:
    """Fit a detector to inputs (N, 3, h, w) uint8 (``detector_inputs`` at ``config.input_size``) and 0/1 labels
    (N,); ``values`` (N,) are the tube values, needed for ``soft_label_m``; ``targets`` (N,) in [0, 1], when given,
    are fitted in place of the labels (a teacher's scores: ``safety.detector.distil``); ``features``, the inputs'
    ``cache_features`` when already computed (effnet-lite0). Returns it and metrics."""
    x_all = np.asarray(inputs)
    y_all = np.asarray(labels)
    w, h = config.input_size
    if x_all.shape[1:] != (3, h, w) or x_all.dtype != np.uint8:
        raise InputError(
            f"`inputs` must be detector_inputs of shape (N, 3, {h}, {w}) uint8; got {x_all.shape} {x_all.dtype}."
        )
    if y_all.shape != (len(x_all),) or not np.isin(y_all, (0, 1)).all():
        raise InputError(f"`labels` must be ({len(x_all)},) of 0/1; got shape {y_all.shape}.")
    if len(np.unique(y_all)) < 2:
        raise InputError("`labels` must hold both classes (safe 0 and failure 1); got one class only.")
    cfg = config
    target = _targets(y_all, cfg, values, targets)
    rng = np.random.default_rng(cfg.seed)
    perm = rng.permutation(len(x_all))
    n_val = round(len(x_all) * cfg.val_fraction)
    val, tr = perm[:n_val], perm[n_val:]
    torch.manual_seed(cfg.seed)
    device = resolve_device(cfg.device)
    net, fitted, x = _network_and_inputs(x_all, cfg, progress, features)
    fitted.to(device)
    opt = torch.optim.Adam([p for p in fitted.parameters() if p.requires_grad], lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    tr_rows = torch.from_numpy(tr)
    y_tr = torch.from_numpy(target[tr].astype(np.float32))  # (Ntr,)
    t0 = time.perf_counter()
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"))
    loss_sum = 0.0
    with Progress(*columns, TimeElapsedColumn(), disable=not progress) as bar:
        task = bar.add_task("train detector", total=cfg.epochs)
        fitted.train()
        for _ in range(cfg.epochs):
            order = torch.randperm(len(tr), generator=gen)
            loss_sum = 0.0
            for i in range(0, len(tr), cfg.batch_size):
                idx = order[i : i + cfg.batch_size]
                xb = x[tr_rows[idx]]
                if cfg.augment:  # floats in [0, 255]: the network standardises them as it does uint8
                    xb = (augment_batch(xb, gen) / 255.0 - 0.5) * 4.0
                loss = nn.functional.binary_cross_entropy_with_logits(
                    fitted(xb.to(device)), y_tr[idx].to(device)
                )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                loss_sum += loss.item() * len(idx)
            bar.update(task, description=f"train detector  loss {loss_sum / len(tr):.3f}")
            bar.advance(task)
    det = FailureDetector(net.cpu().eval())
    metrics: dict[str, Any] = {
        "n_train": len(tr),
        "n_val": n_val,
        "failure_share": float(y_all.mean()),
        "train_loss": loss_sum / len(tr),
        "seconds": time.perf_counter() - t0,
        "config": cfg.model_dump(),
    }
    if n_val:
        s = det.score_inputs(x_all[val])
        metrics["val_accuracy"] = float(((s >= 0.5) == (y_all[val] == 1)).mean())
    det.card["training"] = metrics
    return det, metrics
