"""A Neural Reachable Tube: the trained value network with its domain and condition table.

``NRT(d) = {x : V(x, d, T) <= 0}``: the states from which the closed loop leaves the runway
within ``T`` under condition ``d``. On disk a tube is ``DIR/model.pt`` (the network's
``state_dict``) and ``DIR/card.json`` (architecture, normalisation, domain, condition table,
training config and data hash, metrics, code version); it loads with
``torch.load(weights_only=True)``, no pickled objects. Slices and volumes are computed from
it (``reachability.sets``), never stored as its only copy.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from airsim.infra import model_files
from airsim.infra.errors import InputError
from airsim.infra.outputs import CARD
from airsim.infra.provenance import code_version, write_json_atomic
from airsim.world.conditions import ConditionError
from reachability.condition_design import condition_vector, inside
from reachability.domain import ConditionTable, Domain
from reachability.sets import Condition, ReachableSet
from reachability.value_net import Architecture, Normalisation, ValueNet

SCHEMA = "tube/1"
WEIGHTS = "model.pt"  # beside its card, CARD
_CHUNK = 65536  # states per forward pass of a query


class Tube(ReachableSet):
    """The NRT: ``value(states, condition) -> V (N,)`` [m] at ``T``, ``contains`` = ``V <= 0``, slices, volumes.

    Queries return ``min(V_net, l(x))``: the avoid value never exceeds the margin
    (``V(x, t) = min over tau <= t of l(x(tau)) <= l(x)``), a bound the network meets only
    approximately (by a few cm over about a quarter of the domain for the test-size net).
    The projection can only move ``V`` toward the true value, and it puts the whole failure
    set ``|px| >= B`` in the tube, as in every avoid tube.
    """

    def __init__(
        self, model: ValueNet, domain: Domain, table: ConditionTable, card: dict[str, Any] | None = None
    ) -> None:
        if model.arch.n_params != table.params.shape[1]:
            raise InputError(
                f"`table` must have {model.arch.n_params} parameters per condition; got {table.params.shape[1]}."
            )
        self.model = model.eval()
        self.domain = domain
        self.table = table
        self.card = dict(card or {})
        self._anywhere = False

    def value(self, states: Any, condition: Condition, time_s: float | None = None) -> np.ndarray:
        """``V(x, d, t)`` (N,) [m] of states (N, 3) at time to go ``time_s`` (default the horizon ``T``).

        ``condition`` is one of the table's; a tube trained on a condition range (``continuous``)
        also answers at any point of its box (``condition_box``): a name ``hour=H,cloud=C``, an
        ``airsim.Condition`` or its vector.
        """
        p = self.parameters(condition)
        x = self.domain.check(states)
        T = self.domain.horizon_s
        t = T if time_s is None else float(time_s)
        if not 0.0 <= t <= T:
            raise InputError(f"`time_s` must be in [0, {T:g}] s; got {time_s}.")
        return self._at(x, p, t)

    @property
    def continuous(self) -> bool:
        """Whether the tube answers between its conditions: trained on a condition range, or made so by ``anywhere``."""
        return bool(self.card.get("condition_range")) or getattr(self, "_anywhere", False)

    def anywhere(self) -> Tube:
        """This tube answering at any point of its condition box, also one trained at presets only
        (its answers between them are the network's interpolation of a few points: check them by rollouts)."""
        out = Tube(self.model, self.domain, self.table, self.card)
        out._anywhere = True
        return out

    def condition_box(self) -> tuple[tuple[float, float], ...]:
        """(lo, hi) per condition parameter: where the tube answers (the box its condition input spans)."""
        lo, hi = self.table.params.min(0).astype(np.float64), self.table.params.max(0).astype(np.float64)
        mid, half = np.asarray(self.model.norm.param_mid), np.asarray(self.model.norm.param_half)
        spread = hi - lo > 1e-6  # a parameter equal in every condition stays at that value
        lo, hi = np.where(spread, mid - half, lo), np.where(spread, mid + half, hi)
        return tuple((float(a), float(b)) for a, b in zip(lo, hi, strict=True))

    def check_condition(self, condition: Condition) -> None:
        self.parameters(condition)

    def parameters(self, condition: Condition) -> np.ndarray:
        """The parameter vector (k,) float32 of a condition of the table or of a point inside ``condition_box``."""
        try:
            return self.table.params[self.table.index(condition)]  # type: ignore[no-any-return]
        except ConditionError:
            raise  # malformed text: one line naming what is accepted
        except InputError:
            if not self.continuous:
                raise
        vec = condition_vector(condition)
        box = np.asarray(self.condition_box())  # (k, 2)
        if inside(vec, box):
            return vec.astype(np.float32)
        where = ", ".join(
            f"{n} {a:g}-{b:g}" for n, (a, b) in zip(self.table.parameter_names, box, strict=True)
        )
        raise InputError(
            f"`condition` must be one of this tube's conditions ({', '.join(self.table.names)}) or a point "
            f"'hour=H,cloud=C' inside its condition box ({where}); got {condition!r}."
        )

    def _values(self, states: np.ndarray, row: int, time_s: float | None = None) -> np.ndarray:
        return self._at(states, self.table.params[row], time_s)

    @torch.no_grad()
    def _at(self, states: np.ndarray, params: np.ndarray, time_s: float | None = None) -> np.ndarray:
        """V (N,) [m] at states (N, 3) float64 for condition parameters (k,), ``min(V_net, l(x))``."""
        device = next(self.model.parameters()).device
        t = self.domain.horizon_s if time_s is None else time_s
        p = torch.from_numpy(np.asarray(params, np.float32)).to(device)  # (k,)
        out = np.empty(len(states))
        for i in range(0, len(states), _CHUNK):
            x = torch.from_numpy(states[i : i + _CHUNK]).to(device=device, dtype=torch.float32)  # (B, 3)
            tt = torch.full((len(x),), t, device=device)  # (B,)
            out[i : i + _CHUNK] = self.model(x, tt, p.expand(len(x), -1)).double().cpu().numpy()
        return np.minimum(out, self.domain.half_width_m - np.abs(states[:, 0]))  # V <= l(x)

    # -- storage ----------------------------------------------------------------------------
    def card_json(self) -> dict[str, Any]:
        """The JSON card: what the tube is, how it was made and how well it did."""
        return {
            **self.card,
            "schema": SCHEMA,
            "architecture": {**self.model.arch.__dict__, "n_inputs": self.model.arch.n_inputs},
            "normalisation": self.model.norm.to_json(),
            "domain": self.domain.to_json(),
            "conditions": self.table.to_json(),
            "code_version": self.card.get("code_version") or code_version(),
        }

    def save(self, directory: str | Path) -> Path:
        """Write ``model.pt`` (state_dict) and ``card.json`` into ``directory``; returns the directory."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        digest = model_files.write_weights(d / WEIGHTS, self.model.state_dict())
        write_json_atomic(d / CARD, {**self.card_json(), "weights_sha256": digest})
        return d

    @classmethod
    def load(cls, directory: str | Path, device: str = "cpu") -> Tube:
        """Read a tube written by ``save`` (weights with ``torch.load(weights_only=True)``)."""
        d = Path(directory)
        card = model_files.read_card(d / CARD, d / WEIGHTS, SCHEMA, "tube")
        arch = model_files.build(
            Architecture,
            {k: v for k, v in card["architecture"].items() if k != "n_inputs"},
            d / CARD,
            "architecture",
        )
        model = ValueNet(arch, Normalisation.from_json(card["normalisation"]))
        model_files.load_state(model, model_files.read_tensors(d / WEIGHTS, device), d / WEIGHTS)
        extra = {
            k: v
            for k, v in card.items()
            if k not in {"schema", "architecture", "normalisation", "domain", "conditions", "weights_sha256"}
        }
        return cls(
            model.to(device),
            Domain.from_json(card["domain"]),
            ConditionTable.from_json(card["conditions"]),
            card=extra,
        )
