"""Several networks of one architecture trained at once: the same recipe and seeds as ``train``, one step for all.

An ensemble's members differ only by seed (initial weights, validation split, batch order). Training
them one after another repeats thousands of tiny steps whose cost is the framework's overhead, not
arithmetic. Here the members' parameters are stacked and every step runs all of them through
``torch.func.vmap``: member ``m`` still sees its own split and its own batches in its own order, and
the loss is the sum of the members' mean-squared errors, so each member's gradient is its own::

    L = sum_m mean_b (z_m(x_mb) - y_mb)^2

Adam and the cosine schedule act element by element, so the stacked optimiser is the members'
optimisers side by side. The result equals ``train`` per seed up to floating-point rounding.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from rich.progress import Progress
from torch import nn
from torch.func import functional_call, stack_module_state, vmap

from airsim.infra.errors import InputError
from airsim.taxinet.networks import TaxiNetwork
from airsim.taxinet.training import TrainConfig, _initial_model, _rmse, features_of, split_indices


class _Raw(nn.Module):
    """``forward`` is the network's normalised output ``z`` (what training fits)."""

    def __init__(self, net: TaxiNetwork) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net.normalised(x)


def train_together(
    inputs: np.ndarray,
    targets: np.ndarray,
    configs: Sequence[TrainConfig],
    *,
    threads: int | None = None,
    progress: bool = False,
) -> list[tuple[TaxiNetwork, dict[str, Any]]]:
    """``train(inputs, targets, **asdict(c))`` for every config ``c`` at once; they must differ only in ``seed``.

    Returns ``(model, metrics)`` per config, in order (metrics as ``train``'s, without the curve).
    """
    cfgs = list(configs)
    if not cfgs:
        raise InputError("`configs` must hold at least one training config; got none.")
    shared = {(c.arch, c.epochs, c.batch_size, c.lr, c.val_fraction, c.schedule, c.device) for c in cfgs}
    if len(shared) != 1 or len({c.seed for c in cfgs}) != len(cfgs):
        raise InputError(f"`configs` must differ only in their (distinct) seeds; got {cfgs}.")
    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        return _fit_together(inputs, targets, cfgs, progress)
    finally:
        torch.set_num_threads(before)


def _fit_together(
    inputs: np.ndarray, targets: np.ndarray, cfgs: list[TrainConfig], progress: bool
) -> list[tuple[TaxiNetwork, dict[str, Any]]]:
    c0 = cfgs[0]
    x_all = features_of(inputs, c0.arch)  # (N, *feature_shape)
    y_all = np.asarray(targets, np.float64)
    if y_all.shape != (len(x_all), 2) or not np.isfinite(y_all).all():
        raise InputError(
            f"`targets` must be finite (CTE, HE) rows of shape ({len(x_all)}, 2); got {y_all.shape}."
        )
    splits, models, scales = [], [], []
    for c in cfgs:
        val, tr = split_indices(len(x_all), c.val_fraction, c.seed)
        mean, std = y_all[tr].mean(axis=0), np.maximum(y_all[tr].std(axis=0), 1e-6)  # (2,), (2,)
        model, mean, std = _initial_model(c.arch, c.seed, None, mean, std, x_all[tr])
        splits.append((val, tr))
        models.append(model)
        scales.append((mean, std))
    x_tr = torch.from_numpy(np.stack([x_all[tr] for _, tr in splits]))  # (M, Ntr, *feature_shape)
    z_tr = torch.from_numpy(
        np.stack([(y_all[tr] - m) / s for (_, tr), (m, s) in zip(splits, scales, strict=True)]).astype(
            np.float32
        )
    )  # (M, Ntr, 2)
    t0 = time.perf_counter()
    params = _steps([_Raw(m) for m in models], x_tr, z_tr, cfgs, progress)
    seconds = time.perf_counter() - t0
    out = []
    for i, (model, (val, tr), (mean, _)) in enumerate(zip(models, splits, scales, strict=True)):
        with torch.no_grad():
            for name, p in params.items():
                model.get_parameter(name.removeprefix("net.")).copy_(p[i])
        model.eval()
        with torch.inference_mode():
            pred = model(torch.from_numpy(np.ascontiguousarray(x_all[val]))).double().numpy()  # (Nval, 2)
        metrics = {
            "val_rmse": _rmse(pred, y_all[val]),
            "baseline_rmse": _rmse(np.broadcast_to(mean, (len(val), 2)), y_all[val]),
            "n_train": len(tr),
            "n_val": len(val),
            "seconds": seconds,
            "trained_with": len(cfgs),
        }
        out.append((model, metrics))
    return out


def _steps(
    nets: list[_Raw], x_tr: torch.Tensor, z_tr: torch.Tensor, cfgs: list[TrainConfig], progress: bool
) -> dict[str, torch.Tensor]:
    """The Adam epochs of all members at once; returns the stacked trained parameters (name -> (M, ...))."""
    c0 = cfgs[0]
    params, buffers = stack_module_state(nets)  # type: ignore[arg-type]
    base = copy.deepcopy(nets[0]).to("meta")

    def raw(p: dict[str, torch.Tensor], b: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        return functional_call(base, (p, b), (x,))  # type: ignore[no-any-return]

    batched = vmap(raw)
    opt = torch.optim.Adam(list(params.values()), lr=c0.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, c0.epochs) if c0.schedule == "cosine" else None
    gens = [torch.Generator().manual_seed(c.seed) for c in cfgs]
    rows = torch.arange(len(cfgs))[:, None]  # (M, 1)
    n = x_tr.shape[1]
    with Progress(disable=not progress) as bar:
        task = bar.add_task(f"train {len(cfgs)} x {c0.arch} together", total=c0.epochs)
        for _ in range(c0.epochs):
            perms = torch.stack([torch.randperm(n, generator=g) for g in gens])  # (M, Ntr)
            for i in range(0, n, c0.batch_size):
                idx = perms[:, i : i + c0.batch_size]  # (M, B)
                pred = batched(params, buffers, x_tr[rows, idx])  # (M, B, 2)
                loss = ((pred - z_tr[rows, idx]) ** 2).mean(dim=(1, 2)).sum()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            if sched is not None:
                sched.step()
            bar.advance(task)
    return {k: v.detach() for k, v in params.items()}
