"""Where DeepReach evaluates its loss: uniform collocation points over (and past) the domain, and a
residual-weighted pool near the tube's boundary (``FocusPool``)."""

from __future__ import annotations

from typing import Any

import torch

from reachability.hjb import hjb_residual
from reachability.policy_field import PolicyField
from reachability.value_net import ValueNet


def sample_points(
    field: PolicyField,
    n: int,
    t_max: float,
    gen: torch.Generator,
    beyond: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Uniform collocation points: states (n, 3) over the domain, times (n,) in [0, t_max], conditions (n,).

    ``beyond`` (px m, py m, theta deg) widens the box: px and theta on both sides, py past
    ``py_max`` only. ``V`` at a state is carried along its trajectory, which leaves the
    domain through its edges (the aircraft only moves down the runway, and turns past the
    theta range). Without collocation points out there the network is free to make up the
    values that flow back in. The policy field holds its boundary value outside its grid, as
    the references assume.
    """
    lo = torch.from_numpy(field.domain.lower).float()
    hi = torch.from_numpy(field.domain.upper).float()
    bx, by, bt = beyond
    lo = lo - torch.tensor([bx, 0.0, bt])
    hi = hi + torch.tensor([bx, by, bt])
    x = lo + (hi - lo) * torch.rand(n, 3, generator=gen)  # (n, 3)
    t = t_max * torch.rand(n, generator=gen)  # (n,)
    c = torch.randint(len(field.table), (n,), generator=gen)  # (n,)
    return x, t, c


class FocusPool:
    """Residual-weighted collocation near the zero level set: a uniform pool scored by ``|r| exp(-|V| / band)``.

    A uniform batch spends most of its points where ``V`` is already right. The tube is the
    sign of ``V`` at ``T``, and its zero level set evolves by the HJB-VI locally, so the points
    that decide it are those with small ``|V|`` (at every ``t``) where the residual is large
    (RAR-D, restricted to a band). Every ``every`` steps the pool is redrawn over
    ``[0, t_max]`` and rescored with the current network; in between, ``draw`` picks points in
    proportion to their weight.
    """

    def __init__(
        self, size: int, every: int, band_m: float = 1.0, beyond: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> None:
        self.size, self.every, self.band_m, self.beyond = size, every, band_m, beyond
        self.points: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None  # (N, 3), (N,), (N,)
        self.weights: torch.Tensor | None = None  # (N,) |r| exp(-|V| / band)
        self.refreshed_at = -1

    def refresh(
        self,
        step: int,
        model: ValueNet,
        field: PolicyField,
        params: torch.Tensor,
        t_max: float,
        gen: torch.Generator,
        device: torch.device,
        chunk: int = 16384,
    ) -> None:
        """Redraw and rescore the pool when ``every`` steps have passed since the last refresh."""
        if self.points is not None and step - self.refreshed_at < self.every:
            return
        x, t, c = sample_points(field, self.size, t_max, gen, self.beyond)
        scores = []
        for i in range(0, self.size, chunk):
            xs, ts, cs = (a[i : i + chunk].to(device) for a in (x, t, c))
            r, v = hjb_residual(model, field, params, xs, ts, cs)
            scores.append((r.detach().abs() * torch.exp(-v.detach().abs() / self.band_m)).cpu())
        self.points, self.weights, self.refreshed_at = (x, t, c), torch.cat(scores), step

    def draw(self, n: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``n`` points of the pool, with replacement, in proportion to their weights."""
        assert self.points is not None and self.weights is not None, "refresh() before draw()"
        w = self.weights.double() + 1e-12  # a pool with r = 0 everywhere falls back to uniform
        idx = torch.multinomial(w, n, replacement=True, generator=gen)  # (n,)
        x, t, c = self.points
        return x[idx], t[idx], c[idx]

    def state(self) -> dict[str, Any]:
        if self.points is None or self.weights is None:
            return {}
        x, t, c = self.points
        return {"x": x, "t": t, "c": c, "weights": self.weights, "refreshed_at": self.refreshed_at}

    def load(self, state: dict[str, Any]) -> None:
        if state:
            self.points = (state["x"], state["t"], state["c"])
            self.weights, self.refreshed_at = state["weights"], int(state["refreshed_at"])
