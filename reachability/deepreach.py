"""DeepReach for a fixed policy: fit ``V(x, d, t)`` to the avoid HJB variational inequality.

With ``t`` the time to go (``V(x, d, 0) = l(x)``; the paper's real time ``s = T - t``, so its
``D_s V = -D_t V``), the value of the closed loop ``x' = f(x, u(x, d))`` is
``V(x, d, t) = min over tau in [0, t] of l(x(tau))`` and solves::

    0 = min{ grad_x V . f(x, u(x, d)) - D_t V,  l(x) - V }            (HJB-VI, avoid, no control)

The policy enters only through ``u`` from the ``PolicyField`` of the samples (no optimisation
over controls). The loss on a batch of uniform points ``(x, d, t)`` is::

    L = L_ham + lambda L_init,   L_ham = mean |min{grad_x V . f - D_t V, l - V}|,
                                 L_init = mean |V(x, d, 0) - l(x)|      (vanilla form only)

with input gradients from ``torch.autograd.grad``. Training first fits ``t = 0``
(``pretrain_fraction`` of the iterations), then grows ``t_max`` linearly from 0 to ``T`` over
``curriculum_fraction`` of the rest, sampling ``t ~ U[0, t_max]``, then trains on ``[0, T]``.
Collocation states reach past the domain (``beyond_*``: px and theta both sides, py past
``py_max``), where the trajectories from its edges go and its edge values come from. With
``focus_fraction > 0`` that share of each batch after pretraining is drawn from a pool of
points in proportion to their residual near the zero level set (``FocusPool``, RAR-D in a
band of ``V``), so the steps go to the tube's boundary rather than to where ``V`` is
already right. With ``supervise_points > 0`` (the default) each step after pretraining adds
``L_sup = mean |V(x, d, t) - V_rollout|`` (weight ``supervise_weight``) on that many points
of a pool of the sampled policy's own closed-loop trajectories (``RolloutTargets``: the
interpolated field simulated, no renders). The residual alone blurs the cliffs a vision
policy puts in ``V``, where neighbouring trajectories part; the rollout values pin them.
Checkpoints every ``checkpoint_every`` steps hold the weights, Adam's state, the sampler's
generator, the focus pool and the loss history, so ``train(..., resume=True)`` continues a run exactly.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from airsim.infra.errors import InputError
from airsim.infra.provenance import code_version
from airsim.infra.torch_device import resolve_device
from reachability.collocation import FocusPool, sample_points
from reachability.hjb import hjb_residual, nrt_loss
from reachability.nrt_config import RESUMABLE, TrainConfig
from reachability.policy_field import PolicyField
from reachability.rollout_targets import RolloutTargets
from reachability.samples import PolicySamples
from reachability.tube import Tube
from reachability.value_net import Normalisation, ValueNet

__all__ = ["TrainConfig", "residual_metrics", "train"]  # the config lives in reachability.nrt_config
CHECKPOINTS = "checkpoints"
_KEEP = 2  # checkpoint files kept in the output folder


def _data_hash(policy: PolicySamples | PolicyField) -> str:
    if isinstance(policy, PolicySamples):
        return policy.content_hash()
    return hashlib.sha256(policy.values.cpu().numpy().tobytes()).hexdigest()


def _last_checkpoint(out: Path) -> Path | None:
    files = sorted((out / CHECKPOINTS).glob("checkpoint-*.pt")) if (out / CHECKPOINTS).is_dir() else []
    return files[-1] if files else None


def _save_checkpoint(out: Path, state: dict[str, Any], step: int) -> None:
    d = out / CHECKPOINTS
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".checkpoint-{step:07d}.pt.tmp"
    with open(tmp, "wb") as f:  # the archive's root is then "archive", whatever the file's name
        torch.save(state, f)
    tmp.replace(d / f"checkpoint-{step:07d}.pt")
    for old in sorted(d.glob("checkpoint-*.pt"))[:-_KEEP]:
        old.unlink(missing_ok=True)


def _field_digest(field: PolicyField) -> str:
    """Hash of what the NRT learns from: the policy values, their grid, domain and condition table."""
    h = hashlib.sha256(field.values.detach().cpu().numpy().tobytes())
    h.update(
        json.dumps([field.domain.to_json(), field.table.to_json()], sort_keys=True, default=str).encode()
    )
    return h.hexdigest()[:16]


def condition_box(
    cfg: TrainConfig, policy: PolicySamples | PolicyField
) -> tuple[tuple[float, float], ...] | None:
    """The box the condition input is normalised over: the config's, else the samples' condition range, else None."""
    if cfg.condition_range is not None:
        return tuple((float(a), float(b)) for a, b in cfg.condition_range)
    design = policy.config.get("condition_range") if isinstance(policy, PolicySamples) else None
    if design:
        return (tuple(design["hours"]), tuple(design["clouds"]))  # type: ignore[return-value]
    return None


def _steps(
    run: _Run,
    opt: torch.optim.Optimizer,
    history: list[list[float]],
    start: int,
    end: int,
    progress: bool,
    checkpoint: Callable[[int], None],
) -> None:
    """Steps ``start..end`` of a run, each appending its row of ``HISTORY``, with the progress bar and the checkpoints."""
    cfg = run.cfg
    with _progress_bar(progress) as bar:
        task = bar.add_task(
            "train", total=cfg.iterations, completed=start, ham=0.0, init=0.0, sup=0.0, tmax=0.0
        )
        for step in range(start, end):
            history.append(_step(run, step, opt))
            if (step + 1) % 10 == 0 or step + 1 == end:
                h = dict(zip(HISTORY, history[-1], strict=True))
                bar.update(
                    task,
                    completed=step + 1,
                    ham=h["l_ham"],
                    init=h["l_init"],
                    sup=h["l_sup"],
                    tmax=h["t_max"],
                )
            if (step + 1) % cfg.checkpoint_every == 0 and step + 1 < end:
                checkpoint(step + 1)
    if end > start:
        checkpoint(end)


def train(
    policy: PolicySamples | PolicyField,
    config: TrainConfig | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    stop_at: int | None = None,
    stale: Literal["error", "restart"] = "error",
) -> Tube:
    """Train the NRT of a sampled policy; returns the ``Tube`` (also saved into ``out`` when given).

    ``out`` holds ``checkpoints/checkpoint-<step>.pt`` and, at the end, the tube (``model.pt``,
    ``card.json``). ``resume=True`` continues from the last checkpoint there (its config must
    equal ``config`` but for ``iterations`` and ``checkpoint_every``); without one it starts
    afresh. ``stop_at`` ends the run after that many steps in all (the schedule still follows
    ``config.iterations``), e.g. to split a long run. A checkpoint trained on other policy
    samples or with another config is an error (``stale="error"``) or is discarded for a fresh
    start (``"restart"``: a stage whose inputs or code changed).
    """
    cfg = config or TrainConfig()
    device = resolve_device(cfg.device)
    field = (policy if isinstance(policy, PolicyField) else PolicyField.from_samples(policy)).to(device)
    domain, table = field.domain, field.table
    torch.manual_seed(cfg.seed)
    model = ValueNet(
        replace(cfg.architecture, n_params=table.params.shape[1]),
        Normalisation.of(domain, table, condition_box(cfg, policy)),
    ).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    params = torch.from_numpy(table.params).to(device)  # (C, k)
    out_dir = Path(out) if out is not None else None
    data_digest = _field_digest(field)
    focus = FocusPool(cfg.focus_pool, cfg.focus_every, cfg.focus_band_m, cfg.beyond)
    state = _resumable_state(out_dir, cfg, data_digest, stale, device) if resume else None
    history, start, elapsed0 = _restore(state, model, opt, gen, focus)  # rows of HISTORY
    end = cfg.iterations if stop_at is None else min(cfg.iterations, int(stop_at))
    targets = (
        RolloutTargets(field, cfg.supervise_pool, cfg.seed + 2, cfg.beyond) if cfg.supervise_points else None
    )
    run = _Run(cfg, model, field, params, focus, targets, gen, device)
    t0 = time.perf_counter()

    def checkpoint(step: int) -> None:
        if out_dir is not None:
            state = {"model": model.state_dict(), "optimizer": opt.state_dict(), "generator": gen.get_state()}
            _save_checkpoint(
                out_dir,
                {
                    **state,
                    "history": torch.tensor(history, dtype=torch.float64).reshape(-1, len(HISTORY)),
                    "step": step,
                    "elapsed_s": elapsed0 + time.perf_counter() - t0,
                    "config": asdict(cfg),
                    "data_digest": data_digest,
                    "focus": focus.state(),
                },
                step,
            )

    model.train()
    _steps(run, opt, history, start, end, progress, checkpoint)
    model.eval()
    tube = Tube(model, domain, table)
    tube.card = _card(tube, policy, field, cfg, history, end, elapsed0 + time.perf_counter() - t0)
    if out_dir is not None and end == cfg.iterations:
        tube.save(out_dir)
    return tube


HISTORY = ("step", "l_ham", "l_init", "t_max", "l_sup")  # the columns of the loss history


def _card(
    tube: Tube,
    policy: PolicySamples | PolicyField,
    field: PolicyField,
    cfg: TrainConfig,
    history: list[list[float]],
    steps_done: int,
    elapsed_s: float,
) -> dict[str, Any]:
    """The tube's card: how it was trained (config, data hash, steps, time) and how well (losses, residual)."""
    return {
        "training": {
            "config": asdict(cfg),
            "data_sha256": _data_hash(policy),
            "policy": policy.config.get("policy") if isinstance(policy, PolicySamples) else None,
            "steps_done": steps_done,
            "train_time_s": round(elapsed_s, 3),
        },
        "metrics": {**_final_losses(history), **residual_metrics(tube, field, seed=cfg.seed + 1)},
        "code_version": code_version(),
        **({"condition_range": [list(b) for b in box]} if (box := condition_box(cfg, policy)) else {}),
    }


def _restore(
    state: dict[str, Any] | None,
    model: ValueNet,
    opt: torch.optim.Optimizer,
    gen: torch.Generator,
    focus: FocusPool,
) -> tuple[list[list[float]], int, float]:
    """Load a checkpoint's weights, optimiser, generator and focus pool; returns (history, step, elapsed s)."""
    if state is None:
        return [], 0, 0.0
    model.load_state_dict(state["model"])
    opt.load_state_dict(state["optimizer"])
    gen.set_state(state["generator"])
    focus.load(state.get("focus", {}))
    history = [list(map(float, r)) for r in state["history"].tolist()]
    return history, int(state["step"]), float(state["elapsed_s"])


def _resumable_state(
    out_dir: Path | None, cfg: TrainConfig, data_digest: str, stale: str, device: torch.device
) -> dict[str, Any] | None:
    """The last checkpoint in ``out_dir`` if it continues this run; a stale one raises or is removed."""
    ckpt = _last_checkpoint(out_dir) if out_dir is not None else None
    if ckpt is None or out_dir is None:
        return None
    try:
        state: dict[str, Any] = torch.load(ckpt, map_location=device, weights_only=True)
        saved, step = dict(state["config"]), int(state["step"])
    except Exception as err:  # truncated, overwritten, or not a checkpoint at all
        first = (str(err).strip().splitlines() or [type(err).__name__])[0].split(". ")[0][:100]
        if stale == "error":
            raise InputError(
                f"checkpoint {ckpt} cannot be read ({first}); delete it to resume from the one before, "
                "or start afresh (--fresh)."
            ) from None
        state, saved, step = {}, {}, -1
    mine = asdict(cfg)
    diff = [k for k in mine if k not in RESUMABLE and saved.get(k) != mine[k]]
    if step < 0:
        why = f"checkpoint {ckpt} cannot be read"
    elif state.get("data_digest") != data_digest:
        why = f"checkpoint {ckpt} was trained on other policy samples; start afresh (--fresh) or choose another --out."
    elif step > cfg.iterations:  # its weights are past the schedule asked for: they cannot be un-trained
        why = (
            f"`iterations` must be at least the checkpoint's {step} steps to resume ({ckpt}); got "
            f"{cfg.iterations}: start afresh (--fresh) or choose another --out."
        )
    elif diff:  # e.g. a checkpoint of an older version, without a field this one has
        k = diff[0]
        why = f"`config.{k}` must equal the checkpoint's to resume ({ckpt.name}: {saved.get(k)!r}); got {mine[k]!r}."
    else:
        return state
    if stale == "error":
        raise InputError(why)
    for old in (out_dir / CHECKPOINTS).glob("checkpoint-*.pt"):
        old.unlink()
    return None


@dataclass
class _Run:
    """What every step of one training run reads: its config, the network and its inputs, the samplers."""

    cfg: TrainConfig
    model: ValueNet
    field: PolicyField
    params: torch.Tensor  # (C, k) condition parameters
    focus: FocusPool
    targets: RolloutTargets | None
    gen: torch.Generator
    device: torch.device


def _step(run: _Run, step: int, opt: torch.optim.Optimizer) -> list[float]:
    """One Adam step on the NRT loss of a fresh batch; returns its row of the loss history (``HISTORY``)."""
    cfg = run.cfg
    for g in opt.param_groups:
        g["lr"] = cfg.lr_at(step)
    t_max = cfg.t_max(step, run.field.domain.horizon_s)
    points, supervised = _batch(run, step, t_max)
    losses = nrt_loss(
        run.model,
        run.field,
        run.params,
        points,
        vanilla=cfg.form == "vanilla",
        init_weight=cfg.init_weight,
        supervised=supervised,
        supervise_weight=cfg.supervise_weight,
    )
    opt.zero_grad(set_to_none=True)
    losses.total.backward()  # type: ignore[no-untyped-call]
    opt.step()
    return [
        float(step),
        float(losses.ham.detach()),
        float(losses.init.detach()),
        t_max,
        float(losses.sup.detach()),
    ]


def _batch(
    run: _Run, step: int, t_max: float
) -> tuple[
    tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor] | None,
]:
    """One step's collocation points (uniform, plus the focus pool's share after pretraining) and
    rollout targets, drawn from ``gen`` in a fixed order so that a resumed run draws the same."""
    cfg, field, gen, device = run.cfg, run.field, run.gen, run.device
    pre = round(cfg.pretrain_fraction * cfg.iterations)
    n_focus = round(cfg.focus_fraction * cfg.points)
    focusing = n_focus > 0 and step >= pre
    x, t, c = sample_points(field, cfg.points - focusing * n_focus, t_max, gen, cfg.beyond)
    if focusing:
        run.focus.refresh(step, run.model, field, run.params, t_max, gen, device)
        x, t, c = (torch.cat(ab) for ab in zip((x, t, c), run.focus.draw(n_focus, gen), strict=True))
    x, t, c = x.to(device), t.to(device), c.to(device)
    n_init = round(cfg.init_points_fraction * cfg.points) if cfg.form == "vanilla" else 0
    if n_init and step >= pre:
        t[:n_init] = 0.0  # L_init's points
    supervised: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor] | None = None
    if run.targets is not None and step >= pre:
        xs, ts, cs, vs = (a.to(device) for a in run.targets.draw(cfg.supervise_points, t_max, gen))
        supervised = (xs, ts, cs, vs)
    return (x, t, c), supervised


def _progress_bar(enabled: bool) -> Progress:
    columns = (
        TextColumn("[bold]NRT[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(
            "L_ham {task.fields[ham]:.4f}  L_init {task.fields[init]:.4f}  L_sup {task.fields[sup]:.4f}  "
            "t_max {task.fields[tmax]:.1f} s"
        ),
        TimeRemainingColumn(),
    )
    return Progress(*columns, disable=not enabled, transient=True)


def _final_losses(history: list[list[float]], last: int = 50) -> dict[str, float]:
    if not history:
        return {}
    h = np.asarray(history[-last:])  # (last, len(HISTORY))
    col = {name: h[:, i] for i, name in enumerate(HISTORY)}
    return {f"loss_{k}": float(col[f"l_{k}"].mean()) for k in ("ham", "init", "sup")}


def residual_metrics(tube: Tube, field: PolicyField, n: int = 16384, seed: int = 1) -> dict[str, float]:
    """HJB-VI residual ``|r|`` on ``n`` fresh uniform points with ``t ~ U[0, T]``: mean, 95th percentile, max."""
    gen = torch.Generator().manual_seed(seed)
    device = next(tube.model.parameters()).device
    field = field.to(device)
    x, t, c = sample_points(field, n, tube.domain.horizon_s, gen)
    params = torch.from_numpy(tube.table.params).to(device)
    r, _ = hjb_residual(tube.model, field, params, x.to(device), t.to(device), c.to(device))
    a = r.detach().abs().double().cpu().numpy()
    return {
        "residual_mean": float(a.mean()),
        "residual_p95": float(np.quantile(a, 0.95)),
        "residual_max": float(a.max()),
    }
