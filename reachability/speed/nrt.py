"""The NRT of the speed pipeline over four states ``(px, py, theta, v)``, trained like the three-state one.

The value of the closed loop of ``reachability.speed.pipeline.SpeedPolicy`` solves the avoid HJB-VI
with the speed as a state::

    0 = min{ grad_(x, v) V . (f(x, u, v), -a phi) - D_t V,  l(x) - V }

``SpeedValueNet`` is the SIREN of ``reachability.value_net`` with one more input,
``z_v = 2 v / v0 - 1``, in the exact-boundary form ``V = l(x) + (t / T) s NN(z)``. Training
follows ``reachability.deepreach`` with the same ``TrainConfig``: uniform collocation over the
domain (and past it by ``beyond``) with ``v ~ U[0, v0]``, pretraining at ``t = 0``, the linear
time curriculum, the cosine learning rate, and rollout supervision on a pool of the sampled
loop's own trajectories (``speed_margins``, no renders). The focus pool and the vanilla form
are not carried over (``focus_fraction`` must be 0, ``form`` "exact"); the run is saved at
its end and a finished run of the same policy and config is loaded, not retrained.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from torch import nn

from airsim.infra import model_files
from airsim.infra.errors import InputError
from airsim.infra.outputs import CARD
from airsim.infra.provenance import code_version, write_json_atomic
from airsim.infra.torch_device import resolve_device
from airsim.loop import dynamics
from reachability.domain import ConditionTable, Domain
from reachability.nrt_config import TrainConfig
from reachability.sets import Condition, ReachableSet
from reachability.speed.pipeline import SpeedPolicy, checked_speeds, speed_margins
from reachability.value_net import Normalisation, SineLayer

SCHEMA = "speed-tube/1"
WEIGHTS = "model.pt"  # beside its card, CARD
_CHUNK = 65536


class SpeedValueNet(nn.Module):
    """``V(x, v, d, t)`` [m] of raw states (B, 4) (px m, py m, theta deg, v m/s), times to go (B,), parameters (B, k)."""

    param_mid: torch.Tensor  # (k,) buffers, rebuilt from the normalisation (not in the state_dict)
    param_half: torch.Tensor  # (k,)

    def __init__(self, hidden: int, layers: int, omega0: float, norm: Normalisation, v0: float) -> None:
        super().__init__()
        self.norm, self.v0 = norm, float(v0)
        self.shape = {"hidden": hidden, "layers": layers, "omega0": omega0}
        sizes = [5 + len(norm.param_mid)] + [hidden] * layers
        self.hidden = nn.Sequential(
            *[SineLayer(a, b, omega0, first=i == 0) for i, (a, b) in enumerate(itertools.pairwise(sizes))]
        )
        self.out = nn.Linear(hidden, 1)
        with torch.no_grad():
            bound = math.sqrt(6.0 / hidden) / omega0
            self.out.weight.uniform_(-bound, bound)
        self.register_buffer("param_mid", torch.tensor(norm.param_mid), persistent=False)
        self.register_buffer("param_half", torch.tensor(norm.param_half), persistent=False)

    def forward(self, states: torch.Tensor, t: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        n = self.norm
        z = torch.cat(
            [
                states[:, 0:1] / n.px_scale_m,
                (states[:, 1:2] - n.py_mid_m) / n.py_half_m,
                (states[:, 2:3] - n.theta_mid_deg) / n.theta_half_deg,
                2.0 * states[:, 3:4] / self.v0 - 1.0,
                t[:, None] / n.horizon_s,
                (params.to(states.dtype) - self.param_mid) / self.param_half,
            ],
            dim=1,
        )  # (B, 5 + k)
        margin = n.half_width_m - states[:, 0].abs()  # (B,) l(x)
        return margin + (t / n.horizon_s) * n.value_scale_m * self.out(self.hidden(z))[:, 0]


class SpeedTube(ReachableSet):
    """The speed pipeline's NRT: ``V(x, v, d)`` at ``T``; 3-state queries (volumes, slices, verification) at ``v0``."""

    def __init__(
        self, model: SpeedValueNet, domain: Domain, table: ConditionTable, card: dict[str, Any] | None = None
    ) -> None:
        self.model, self.domain, self.table = model.eval(), domain, table
        self.card = dict(card or {})

    @property
    def v0(self) -> float:
        return self.model.v0

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        return self.values_at_speed(states, np.full(len(states), self.v0), row)

    @torch.no_grad()
    def values_at_speed(self, states: np.ndarray, speed_mps: np.ndarray, row: int) -> np.ndarray:
        """``V`` (N,) [m] at states (N, 3) with speeds (N,), condition row ``row``; never above ``l(x)``."""
        p = torch.from_numpy(self.table.params[row])  # (k,)
        x4 = np.concatenate([states, np.asarray(speed_mps, np.float64)[:, None]], axis=1)
        out = np.empty(len(states))
        for i in range(0, len(x4), _CHUNK):
            x = torch.from_numpy(x4[i : i + _CHUNK]).float()
            t = torch.full((len(x),), self.domain.horizon_s)
            out[i : i + _CHUNK] = self.model(x, t, p.expand(len(x), -1)).double().numpy()
        return np.minimum(out, self.domain.half_width_m - np.abs(states[:, 0]))

    def value4(self, states: Any, speed_mps: Any, condition: Condition) -> np.ndarray:
        """``V(x, v, d)`` (N,) [m] of states (N, 3) in the domain and start speeds (N,) in [0, v0]."""
        x = self.domain.check(states)
        return self.values_at_speed(
            x, checked_speeds(speed_mps, len(x), self.v0), self.table.index(condition)
        )

    def save(self, directory: str | Path) -> Path:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        digest = model_files.write_weights(d / WEIGHTS, self.model.state_dict())
        card = {
            **self.card,
            "schema": SCHEMA,
            "network": {**self.model.shape, "v0": self.v0},
            "normalisation": self.model.norm.to_json(),
            "domain": self.domain.to_json(),
            "conditions": self.table.to_json(),
            "weights_sha256": digest,
        }
        write_json_atomic(d / CARD, card)
        return d

    @classmethod
    def load(cls, directory: str | Path) -> SpeedTube:
        d = Path(directory)
        card = model_files.read_card(d / CARD, d / WEIGHTS, SCHEMA, "speed tube")
        net = card["network"]
        model = SpeedValueNet(
            int(net["hidden"]),
            int(net["layers"]),
            float(net["omega0"]),
            Normalisation.from_json(card["normalisation"]),
            float(net["v0"]),
        )
        model_files.load_state(model, model_files.read_tensors(d / WEIGHTS, "cpu"), d / WEIGHTS)
        skip = {"schema", "network", "normalisation", "domain", "conditions", "weights_sha256"}
        return cls(
            model,
            Domain.from_json(card["domain"]),
            ConditionTable.from_json(card["conditions"]),
            {k: v for k, v in card.items() if k not in skip},
        )


def speed_residual(
    model: SpeedValueNet,
    policy: SpeedPolicy,
    params: torch.Tensor,
    x: torch.Tensor,
    t: torch.Tensor,
    c: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``r = min{grad V . f4 - D_t V, l - V}`` (B,) and ``V`` (B,) at states (B, 4), times (B,), conditions (B,)."""
    xg = x.detach().requires_grad_(True)
    tg = t.detach().requires_grad_(True)
    v = model(xg, tg, params[c])
    dv_dx, dv_dt = torch.autograd.grad(v.sum(), (xg, tg), create_graph=True)  # (B, 4), (B,)
    with torch.no_grad():
        fx = policy.f(xg.detach().double(), c).to(x.dtype)  # (B, 4)
        margin = dynamics.failure_margin(xg.detach(), model.norm.half_width_m)
    return torch.minimum((dv_dx * fx).sum(-1) - dv_dt, margin - v), v


def _points(
    policy: SpeedPolicy, n: int, t_max: float, gen: torch.Generator, beyond: tuple[float, float, float]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Uniform (x (n, 4), t (n,), c (n,)): the box (past it by ``beyond``) times ``v in [0, v0]``."""
    d = policy.domain
    bx, by, bt = beyond
    lo = torch.tensor([*(d.lower - np.array([bx, 0.0, bt])), 0.0], dtype=torch.float32)
    hi = torch.tensor([*(d.upper + np.array([bx, by, bt])), policy.v0], dtype=torch.float32)
    x = lo + (hi - lo) * torch.rand(n, 4, generator=gen)
    t = t_max * torch.rand(n, generator=gen)
    c = torch.randint(len(policy.table), (n,), generator=gen)
    return x, t, c


def train_speed(
    policy: SpeedPolicy,
    config: TrainConfig | None = None,
    out: str | Path | None = None,
    progress: bool = True,
) -> SpeedTube:
    """Train the four-state NRT of the speed pipeline ``policy``; saved into ``out`` (and loaded from it when done)."""
    cfg = config or TrainConfig()
    if cfg.form != "exact" or cfg.focus_fraction:
        raise InputError(
            f"`config` must use form 'exact' and focus_fraction 0 for the speed NRT; got {cfg.form!r}, {cfg.focus_fraction}."
        )
    key = {"config": asdict(cfg), "policy_digest": policy.digest()}
    if out is not None and (Path(out) / CARD).is_file():
        done = json.loads((Path(out) / CARD).read_text())
        if done.get("training", {}).get("key") == json.loads(json.dumps(key)):
            return SpeedTube.load(out)
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    norm = Normalisation.of(policy.domain, policy.table)
    model = SpeedValueNet(cfg.hidden, cfg.layers, cfg.omega0, norm, policy.v0).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    params = torch.from_numpy(policy.table.params).to(device)
    T, dt = policy.domain.horizon_s, dynamics.CONTROL_PERIOD_S
    steps = round(T / dt)
    pool = _targets(policy, cfg, steps, dt)
    pre = round(cfg.pretrain_fraction * cfg.iterations)
    history: list[tuple[float, float]] = []
    t0 = time.perf_counter()
    with _bar(progress) as bar:
        task = bar.add_task("train", total=cfg.iterations, ham=0.0, sup=0.0)
        for step in range(cfg.iterations):
            for g in opt.param_groups:
                g["lr"] = cfg.lr_at(step)
            t_max = cfg.t_max(step, T)
            x, t, c = (a.to(device) for a in _points(policy, cfg.points, t_max, gen, cfg.beyond))
            r, _ = speed_residual(model, policy, params, x, t, c)
            l_ham = r.abs().mean()
            l_sup = torch.zeros((), device=device)
            if pool is not None and step >= pre:
                xs, ts, cs, vs = (a.to(device) for a in _draw(pool, cfg.supervise_points, t_max, dt, gen))
                l_sup = (model(xs, ts, params[cs]) - vs).abs().mean()
            loss = l_ham + cfg.supervise_weight * l_sup
            opt.zero_grad(set_to_none=True)
            loss.backward()  # type: ignore[no-untyped-call]
            opt.step()
            history.append((float(l_ham.detach()), float(l_sup.detach())))
            if (step + 1) % 10 == 0 or step + 1 == cfg.iterations:
                bar.update(task, completed=step + 1, ham=history[-1][0], sup=history[-1][1])
    model.eval()
    h = np.asarray(history[-50:])
    card = {
        "training": {
            "key": key,
            "decel_mps2": policy.decel_mps2,
            "v0": policy.v0,
            "flagged_fraction": round(policy.flagged_fraction(), 4),
            "train_time_s": round(time.perf_counter() - t0, 1),
        },
        "metrics": {"loss_ham": float(h[:, 0].mean()), "loss_sup": float(h[:, 1].mean())},
        "code_version": code_version(),
    }
    tube = SpeedTube(model.cpu(), policy.domain, policy.table, card)
    if out is not None:
        tube.save(out)
    return tube


def _targets(
    policy: SpeedPolicy, cfg: TrainConfig, steps: int, dt: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
    """Rollout supervision: starts (n, 4), conditions (n,), running minima (n, K + 1) of the sampled loop."""
    if not cfg.supervise_points:
        return None
    gen = torch.Generator().manual_seed(cfg.seed + 2)
    x0, _, c = _points(policy, cfg.supervise_pool, 0.0, gen, cfg.beyond)
    return x0, c, speed_margins(policy, x0.double(), c, dt, steps, every_step=True).float()


def _draw(
    pool: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    n: int,
    t_max: float,
    dt: float,
    gen: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    x0, c, values = pool
    k_max = min(values.shape[1] - 1, math.floor(t_max / dt + 1e-9))
    idx = torch.randint(len(x0), (n,), generator=gen)
    k = torch.randint(k_max + 1, (n,), generator=gen)
    return x0[idx], k.float() * dt, c[idx], values[idx, k]


def _bar(enabled: bool) -> Progress:
    return Progress(
        TextColumn("[bold]speed NRT[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("L_ham {task.fields[ham]:.4f}  L_sup {task.fields[sup]:.4f}"),
        TimeRemainingColumn(),
        disable=not enabled,
        transient=True,
    )
