"""The failure detector: a compact CNN ``sigma(I) in [0, 1]`` that flags images from which the closed loop fails.

Input: the whole camera frame, colour kept (night and haze are what the detector must
notice, so brightness is not normalised away as TaxiNet's crop is), area-resized to
90 x 50 (a quarter of the 360 x 200 capture, the resize's fast integer path) and scaled to
[0, 1], then standardised as ``4 (x - 0.5)``. Network: four strided 3x3 convolutions (8, 16,
32, 32 channels, ReLU) down to 32 x 4 x 6, then 768 -> 64 -> 1. Trained from scratch (no
pretrained weights exist here) with binary cross-entropy and Adam. Sized so that detector and VBC together keep 0.8x of the
VBC's control rate: about 0.3 ms per frame on one CPU core, against 0.7 ms for a
128 x 64 input with twice the channels.

On disk: ``NAME.pt`` (the ``state_dict``) and ``NAME.json`` (the card: architecture, input
size, training data digest, metrics, and the conformal threshold with ``n``, ``k``, ``qhat``
once calibrated). It loads with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from torch import nn

from airsim import model_files
from airsim.errors import InputError
from airsim.provenance import code_version
from airsim.torch_device import check_device, resolve_device
from safety.conformal import Threshold

SCHEMA = "failure-detector/1"
INPUT_SIZE = (90, 50)  # (width, height) of the resized frame
DEFAULT_THRESHOLD = 0.5  # flagging level before calibration ("without CP": qhat = 0.5)


def fd_inputs(images: np.ndarray, size: tuple[int, int] = INPUT_SIZE) -> np.ndarray:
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


class FDNet(nn.Module):
    """The detector's network: uint8 inputs (N, 3, 50, 90) -> failure logits (N,)."""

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


@dataclass(frozen=True)
class FDTrainConfig:
    """Detector training: Adam on binary cross-entropy; sizes for a 2-core CPU (~1 min on 8k images).

    ``channels``/``hidden``/``input_size``: the network; ``augment``: per-image exposure gain
    in [1/1.5, 1.5], sensor noise up to 4 levels and shifts of up to 2 px, drawn per batch;
    ``soft_label_m``: targets ``sigmoid(-V / soft_label_m)`` from the tube value ``V`` [m]
    instead of hard 0/1, so states at the tube's boundary weigh as the uncertain cases they are
    (0: hard labels).
    """

    epochs: int = 8
    batch_size: int = 64
    lr: float = 1e-3
    seed: int = 0
    val_fraction: float = 0.1
    channels: tuple[int, ...] = (8, 16, 32, 32)
    hidden: int = 64
    input_size: tuple[int, int] = INPUT_SIZE
    augment: bool = False
    soft_label_m: float = 0.0
    device: str = "cpu"  # "cpu", or "cuda[:i]" where one is present; the saved detector is on the CPU

    def __post_init__(self) -> None:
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
        if min(self.input_size) < 16 or not self.channels or min(self.channels) < 1:
            raise InputError(
                f"`input_size` must be at least 16 x 16 and `channels` positive; got {self.input_size}, {self.channels}."
            )


class FailureDetector:
    """``score(images) -> sigma (N,)`` in [0, 1]; ``flag(images) -> sigma >= threshold`` (bool (N,)).

    ``calibration`` is the conformal threshold (``safety.conformal``); before calibration the
    detector flags at ``sigma >= 0.5``.
    """

    needs_images = True

    def __init__(
        self,
        model: FDNet,
        card: dict[str, Any] | None = None,
        calibration: Threshold | None = None,
        batch_size: int = 256,
    ) -> None:
        self.model = model.eval()
        self.card = dict(card or {})
        self.calibration = calibration
        self.batch_size = batch_size

    @property
    def threshold(self) -> float:
        """The flagging level on ``sigma``: ``1 - qhat`` once calibrated, else 0.5."""
        return self.calibration.threshold if self.calibration else DEFAULT_THRESHOLD

    @property
    def input_size(self) -> tuple[int, int]:
        """(width, height) the frames are resized to."""
        return self.model.input_size  # type: ignore[no-any-return]

    @torch.inference_mode()
    def score_inputs(self, inputs: np.ndarray) -> np.ndarray:
        """``sigma`` (N,) float64 of detector inputs (N, 3, h, w) uint8 (``fd_inputs`` at ``input_size``)."""
        out = np.empty(len(inputs))
        for i in range(0, len(inputs), self.batch_size):
            x = torch.from_numpy(np.ascontiguousarray(inputs[i : i + self.batch_size]))
            out[i : i + self.batch_size] = torch.sigmoid(self.model(x)).double().numpy()
        return out

    def score(self, images: np.ndarray) -> np.ndarray:
        """``sigma`` (N,) in [0, 1] of camera images (N, H, W, 3) uint8: the failure probability."""
        return self.score_inputs(fd_inputs(images, self.input_size))

    def flag(self, images: np.ndarray) -> np.ndarray:
        """Whether each image (N, H, W, 3) is flagged as leading to failure (bool (N,))."""
        return self.score(images) >= self.threshold

    def calibrated(self, calibration: Threshold) -> FailureDetector:
        """The same network with another threshold."""
        return FailureDetector(self.model, self.card, calibration, self.batch_size)

    # -- storage ----------------------------------------------------------------------------
    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write ``NAME.pt`` and ``NAME.json`` at ``path`` (``NAME`` or ``NAME.pt``); returns the ``.pt`` path.

        An existing detector is replaced only with ``overwrite`` (the output rule), and a file that
        is not a saved detector never.
        """
        card = {
            **self.card,
            "schema": SCHEMA,
            "arch_kwargs": self.model.arch_kwargs,
            "input_size": list(self.input_size),
            "calibration": self.calibration.to_json() if self.calibration else None,
            "threshold": self.threshold,
            "code_version": self.card.get("code_version") or code_version(),
        }
        return model_files.write_pair(path, self.model.state_dict(), card, overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> FailureDetector:
        """Read a detector written by ``save`` (weights with ``weights_only=True``)."""
        card, state = model_files.read_pair(path, SCHEMA, "failure detector")
        pt, _ = model_files.pair_paths(path)
        model = model_files.build(FDNet, card.get("arch_kwargs", {}), pt)
        model_files.load_state(model, state, pt)
        cal = card.get("calibration")
        calibration = Threshold(alpha=cal["alpha"], n=cal["n"], k=cal["k"], qhat=cal["qhat"]) if cal else None
        extra = {
            k: v
            for k, v in card.items()
            if k
            not in {
                "schema",
                "arch_kwargs",
                "input_size",
                "calibration",
                "threshold",
                "weights",
                "weights_sha256",
            }
        }
        return cls(model, extra, calibration)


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


def train_detector(
    inputs: np.ndarray,
    labels: np.ndarray,
    config: FDTrainConfig = FDTrainConfig(),
    *,
    values: np.ndarray | None = None,
    progress: bool = True,
) -> tuple[FailureDetector, dict[str, Any]]:
    """Fit a detector to inputs (N, 3, h, w) uint8 (``fd_inputs`` at ``config.input_size``) and 0/1 labels
    (N,); ``values`` (N,) are the tube values, needed for ``soft_label_m``. Returns it and metrics."""
    x_all = np.asarray(inputs)
    y_all = np.asarray(labels)
    w, h = config.input_size
    if x_all.shape[1:] != (3, h, w) or x_all.dtype != np.uint8:
        raise InputError(
            f"`inputs` must be fd_inputs of shape (N, 3, {h}, {w}) uint8; got {x_all.shape} {x_all.dtype}."
        )
    if y_all.shape != (len(x_all),) or not np.isin(y_all, (0, 1)).all():
        raise InputError(f"`labels` must be ({len(x_all)},) of 0/1; got shape {y_all.shape}.")
    if len(np.unique(y_all)) < 2:
        raise InputError("`labels` must hold both classes (safe 0 and failure 1); got one class only.")
    cfg = config
    if cfg.soft_label_m > 0 and (values is None or np.shape(values) != y_all.shape):
        raise InputError(
            f"`soft_label_m` = {cfg.soft_label_m} needs the tube `values` ({len(y_all)},); got none."
        )
    target = (
        soft_targets(np.asarray(values), cfg.soft_label_m)
        if cfg.soft_label_m > 0
        else y_all.astype(np.float64)
    )
    rng = np.random.default_rng(cfg.seed)
    perm = rng.permutation(len(x_all))
    n_val = round(len(x_all) * cfg.val_fraction)
    val, tr = perm[:n_val], perm[n_val:]
    torch.manual_seed(cfg.seed)
    device = resolve_device(cfg.device)
    model = FDNet(cfg.channels, cfg.hidden, cfg.input_size).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    x = torch.from_numpy(np.ascontiguousarray(x_all))  # (N, 3, h, w) uint8, shared with x_all: no copy
    tr_rows = torch.from_numpy(tr)
    y_tr = torch.from_numpy(target[tr].astype(np.float32))  # (Ntr,)
    t0 = time.perf_counter()
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"))
    loss_sum = 0.0
    with Progress(*columns, TimeElapsedColumn(), disable=not progress) as bar:
        task = bar.add_task("train detector", total=cfg.epochs)
        model.train()
        for _ in range(cfg.epochs):
            order = torch.randperm(len(tr), generator=gen)
            loss_sum = 0.0
            for i in range(0, len(tr), cfg.batch_size):
                idx = order[i : i + cfg.batch_size]
                xb = x[tr_rows[idx]]
                if cfg.augment:  # floats in [0, 255]: the network standardises them as it does uint8
                    xb = (augment_batch(xb, gen) / 255.0 - 0.5) * 4.0
                loss = nn.functional.binary_cross_entropy_with_logits(
                    model(xb.to(device)), y_tr[idx].to(device)
                )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                loss_sum += loss.item() * len(idx)
            bar.update(task, description=f"train detector  loss {loss_sum / len(tr):.3f}")
            bar.advance(task)
    det = FailureDetector(model.cpu().eval())
    metrics: dict[str, Any] = {
        "n_train": len(tr),
        "n_val": n_val,
        "failure_share": float(y_all.mean()),
        "train_loss": loss_sum / len(tr),
        "seconds": time.perf_counter() - t0,
        "config": asdict(cfg),
    }
    if n_val:
        s = det.score_inputs(x_all[val])
        metrics["val_accuracy"] = float(((s >= 0.5) == (y_all[val] == 1)).mean())
    det.card["training"] = metrics
    return det, metrics
