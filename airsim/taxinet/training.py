"""Supervised training of a controller network on arrays in memory: MSE on normalised outputs, Adam.

Targets are (CTE [m], HE [deg]) rows. The outputs are normalised by the training split's mean
and standard deviation (stored in the network's buffers), so both errors weigh alike::

    loss = mean(((net_z(x) - (y - mean) / std)) ** 2)

Reported: validation RMSE of each output in its unit, and that of the constant predictor
``y_hat = mean`` (the baseline a network must beat).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from airsim.infra.errors import InputError
from airsim.infra.torch_device import check_device, resolve_device
from airsim.taxinet.networks import OUTPUTS, TaxiNetwork, architecture, build

SCHEDULES = ("constant", "cosine")
VAL_EVERY = 5  # epochs between the validation errors ``metrics["val_curve"]`` records


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of ``train`` (one line each)."""

    arch: str = "tiny"  # registered architecture: "tiny" (TinyTaxiNet) or "cnn"
    seed: int = 0  # seeds the weights, the validation split and the batch order
    epochs: int = 60  # passes over the training split
    batch_size: int = 128  # samples per Adam step
    lr: float = 3e-3  # Adam learning rate
    val_fraction: float = 0.2  # share of the samples held out for validation, in (0, 1)
    device: str = "cpu"  # "cpu", or "cuda[:i]" where one is present; the saved network is on the CPU
    schedule: str = "constant"  # learning rate over the epochs: "constant", or "cosine" (from lr down to 0)

    def __post_init__(self) -> None:
        architecture(self.arch)
        if self.schedule not in SCHEDULES:
            raise InputError(f"`schedule` must be one of {', '.join(SCHEDULES)}; got {self.schedule!r}.")
        check_device(self.device)
        if self.epochs < 1:
            raise InputError(f"`epochs` must be >= 1; got {self.epochs}.")
        if self.batch_size < 1:
            raise InputError(f"`batch_size` must be >= 1; got {self.batch_size}.")
        if not self.lr > 0:
            raise InputError(f"`lr` must be > 0; got {self.lr}.")
        if not 0 < self.val_fraction < 1:
            raise InputError(f"`val_fraction` must be in (0, 1); got {self.val_fraction}.")


def features_of(inputs: np.ndarray, arch: str) -> np.ndarray:
    """Network inputs of ``inputs``: camera images (N, H, W, 3) uint8 are preprocessed, features pass through."""
    a = architecture(arch)
    x = np.asarray(inputs)
    if x.dtype == np.uint8 and x.ndim == 4 and x.shape[-1] == 3:
        return a.features(x)
    if x.shape[1:] != a.feature_shape:
        raise InputError(
            f"`inputs` must be images (N, H, W, 3) uint8 or {arch} features (N, {', '.join(map(str, a.feature_shape))}); "
            f"got {x.dtype} of shape {x.shape}."
        )
    return x.astype(np.float32, copy=False)


def split_indices(
    n: int, val_fraction: float, seed: int, groups: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(validation rows, training rows) of ``n`` samples: the seeded split ``train`` uses.

    With ``groups`` (n,), the ids of each row's source frame (an upsampled image repeats its id),
    the split is drawn over the distinct ids, so no frame sits on both sides: the validation
    rows are one row per validation frame, the training rows every copy of the others.
    """
    if groups is None:
        n_val = round(n * val_fraction)
        order = np.random.default_rng(seed).permutation(n)
        return order[:n_val], order[n_val:]
    g = np.asarray(groups)
    if g.shape != (n,):
        raise InputError(f"`groups` must hold one id per sample, shape ({n},); got shape {g.shape}.")
    ids, first, inv = np.unique(g, return_index=True, return_inverse=True)
    n_val = round(len(ids) * val_fraction)
    order = np.random.default_rng(seed).permutation(len(ids))
    is_val = np.zeros(len(ids), bool)
    is_val[order[:n_val]] = True
    return first[order[:n_val]], np.flatnonzero(~is_val[inv])


def _rmse(pred: np.ndarray, y: np.ndarray) -> dict[str, float]:
    err = np.sqrt(((pred - y) ** 2).mean(axis=0))
    return {name: float(e) for name, e in zip(OUTPUTS, err, strict=True)}


def train(
    inputs: np.ndarray,
    targets: np.ndarray,
    arch: str = "tiny",
    seed: int = 0,
    epochs: int = 60,
    batch_size: int = 128,
    lr: float = 3e-3,
    val_fraction: float = 0.2,
    device: str = "cpu",
    schedule: str = "constant",
    *,
    threads: int | None = None,
    init: TaxiNetwork | None = None,
    groups: np.ndarray | None = None,
    progress: bool = True,
) -> tuple[TaxiNetwork, dict[str, Any]]:
    """Fit a network of ``arch`` to ``targets`` (N, 2) = (CTE [m], HE [deg]); returns ``(model, metrics)``.

    ``inputs`` are camera images (N, H, W, 3) uint8 or already-computed features. The fields
    are those of ``TrainConfig`` (``train(x, y, **asdict(config))``). ``metrics`` holds the
    validation RMSE per output (``val_rmse``), the constant predictor's (``baseline_rmse``),
    the final training loss, sizes, the wall time and the config. ``threads`` sets torch's CPU
    threads for the call (TinyTaxiNet is fastest on 1, far slower on cores another process uses).
    ``init``: fine-tune a copy of this network (of ``arch``) instead of starting from fresh weights; its
    input and output normalisation are kept, so the fine-tuned network reads and speaks as it did.
    ``groups`` (N,): each row's source-frame id; the validation split is drawn over frames (``split_indices``).
    """
    if threads is not None and threads < 1:
        raise InputError(f"`threads` must be >= 1; got {threads}.")
    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        return _fit(
            inputs,
            targets,
            TrainConfig(arch, seed, epochs, batch_size, lr, val_fraction, device, schedule),
            progress,
            init,
            groups,
        )
    finally:
        torch.set_num_threads(before)


def _initial_model(
    arch: str, seed: int, init: TaxiNetwork | None, mean: np.ndarray, std: np.ndarray, x_tr: np.ndarray
) -> tuple[TaxiNetwork, np.ndarray, np.ndarray]:
    """A seeded fresh network normalised on the training split, or a copy of ``init`` keeping its scales."""
    torch.manual_seed(seed)
    model = build(arch, **(init.arch_kwargs if init is not None else {}))
    if init is None:
        model.set_output_normalisation(mean.tolist(), std.tolist())
        model.set_input_normalisation(float(x_tr.mean()), max(float(x_tr.std()), 1e-6))
        return model, mean, std
    try:  # fine-tuning: the parent's weights and normalisations
        model.load_state_dict(init.state_dict())
    except RuntimeError as err:
        raise InputError(f"`init` must be a network of arch {arch!r}: {str(err).splitlines()[0]}") from None
    return model, model.out_mean.double().numpy(), model.out_std.double().numpy()


def _epochs(
    model: TaxiNetwork,
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler | None,
    x_tr: torch.Tensor,
    z_tr: torch.Tensor,
    cfg: TrainConfig,
    validate: Callable[[], dict[str, float]],
    progress: bool,
) -> tuple[float, list[list[float]]]:
    """The Adam epochs on normalised targets: (last epoch's summed loss, the validation curve)."""
    gen = torch.Generator().manual_seed(cfg.seed)
    loss_sum = 0.0
    curve: list[list[float]] = []  # [epoch, CTE RMSE m, HE RMSE deg] every VAL_EVERY epochs
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"))
    with Progress(*columns, TimeElapsedColumn(), disable=not progress) as bar:
        task = bar.add_task(f"train {cfg.arch}", total=cfg.epochs)
        model.train()
        for epoch in range(cfg.epochs):
            perm = torch.randperm(len(x_tr), generator=gen)
            loss_sum = 0.0
            for i in range(0, len(x_tr), cfg.batch_size):
                idx = perm[i : i + cfg.batch_size].to(x_tr.device)
                loss = torch.nn.functional.mse_loss(model.normalised(x_tr[idx]), z_tr[idx])  # (B, 2) -> ()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                loss_sum += loss.item() * len(idx)
            if sched is not None:
                sched.step()
            if epoch % VAL_EVERY == VAL_EVERY - 1 or epoch == cfg.epochs - 1:
                rmse = validate()
                curve.append([epoch + 1, round(rmse["cte_m"], 4), round(rmse["he_deg"], 4)])
                bar.update(
                    task,
                    description=f"train {cfg.arch}  val CTE {rmse['cte_m']:.2f} m  HE {rmse['he_deg']:.2f} deg",
                )
            bar.advance(task)
    return loss_sum, curve


def _fit(
    inputs: np.ndarray,
    targets: np.ndarray,
    cfg: TrainConfig,
    progress: bool,
    init: TaxiNetwork | None = None,
    groups: np.ndarray | None = None,
) -> tuple[TaxiNetwork, dict[str, Any]]:
    arch, seed = cfg.arch, cfg.seed
    x_all = features_of(inputs, arch)  # (N, *feature_shape)
    y_all = np.asarray(targets, np.float64)
    if y_all.shape != (len(x_all), 2) or not np.isfinite(y_all).all():
        raise InputError(
            f"`targets` must be finite (CTE, HE) rows of shape ({len(x_all)}, 2); got shape {y_all.shape}."
        )
    n = len(x_all)
    val, tr = split_indices(n, cfg.val_fraction, seed, groups)
    n_val = len(val)
    if n_val < 1 or len(tr) < 1:
        raise InputError(
            f"`inputs` must hold enough samples for a {cfg.val_fraction} validation split; got {n}."
        )
    mean, std = y_all[tr].mean(axis=0), np.maximum(y_all[tr].std(axis=0), 1e-6)  # (2,), (2,)

    model, mean, std = _initial_model(arch, seed, init, mean, std, x_all[tr])
    device = resolve_device(cfg.device)
    model.to(device)
    x_tr = torch.from_numpy(np.ascontiguousarray(x_all[tr])).to(device)  # (Ntr, *feature_shape)
    z_tr = torch.from_numpy(((y_all[tr] - mean) / std).astype(np.float32)).to(device)  # (Ntr, 2)
    x_val = torch.from_numpy(np.ascontiguousarray(x_all[val])).to(device)  # (Nval, *feature_shape)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs) if cfg.schedule == "cosine" else None

    def validate() -> dict[str, float]:
        model.eval()
        with torch.inference_mode():
            pred = model(x_val).double().cpu().numpy()  # (Nval, 2)
        model.train()
        return _rmse(pred, y_all[val])

    t0 = time.perf_counter()
    loss_sum, curve = _epochs(model, opt, sched, x_tr, z_tr, cfg, validate, progress)
    model.eval()
    val_rmse = validate()
    model.cpu()
    metrics: dict[str, Any] = {
        "val_rmse": val_rmse,
        "baseline_rmse": _rmse(np.broadcast_to(mean, (n_val, 2)), y_all[val]),
        "val_curve": curve,
        "train_loss": loss_sum / len(tr),
        "n_train": len(tr),
        "n_val": n_val,
        "seconds": time.perf_counter() - t0,
        "config": asdict(cfg),
    }
    return model, metrics
