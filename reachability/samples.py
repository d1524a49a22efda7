"""Policy samples: the documented input of every reachability solver (README, "Reachable tubes").

A sample is one evaluation of a closed-loop policy ``u = pi(x, d)`` at a state
``x = (px [m], py [m], theta [deg])`` under a condition ``d``: the state, the condition's
parameter vector and name, the controller's estimate ``(px_hat [m], theta_hat [deg])`` (NaN
where the policy has none) and the yaw rate ``u`` [rad/s]. Any policy, not only TaxiNet, can
be analysed by writing samples in this schema; the solvers see only ``u``.

On disk: ``DIR/samples.npz`` (the arrays) and ``DIR/manifest.json`` (schema, domain,
condition table, grid shape, config, code version, content hash of the arrays).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from airsim.infra.errors import InputError, MissingInput
from airsim.infra.provenance import code_version, read_json, write_json_atomic
from reachability.domain import PY_RANGE_M, THETA_RANGE_DEG, ConditionTable, Domain

SCHEMA = "policy-samples/1"
MANIFEST = "manifest.json"
ARRAYS = "samples.npz"
_NAMES = ("states", "condition", "condition_index", "estimates", "u")


@dataclass
class PolicySamples:
    """Samples ``(x_i, d_i) -> u_i`` of a closed-loop policy over a domain.

    On a grid (``grid_shape = (NX, NY, NT)``) the rows are ordered condition-major, then px,
    py, theta (C order), with ``px = linspace(-X, X, NX)``, ``py = linspace(*py_range_m, NY)``,
    ``theta = linspace(*theta_range_deg, NT)``; scattered samples have ``grid_shape = None``.
    """

    states: np.ndarray  # (N, 3) float32 (px [m], py [m], theta [deg])
    condition: np.ndarray  # (N, k) float32 condition parameters (sun_hour, cloud_cover)
    condition_names: list[str]  # (C,) the table the rows index
    condition_index: np.ndarray  # (N,) int32 row of condition_names
    estimates: np.ndarray  # (N, 2) float32 (px_hat [m], theta_hat [deg]); NaN where none
    u: np.ndarray  # (N,) float32 yaw rate [rad/s]
    domain: Domain
    grid_shape: tuple[int, int, int] | None = None
    config: dict[str, Any] = field(default_factory=dict)  # what produced them (policy, seeds, ...)

    def __post_init__(self) -> None:
        self.states = np.asarray(self.states, np.float32)
        self.condition = np.asarray(self.condition, np.float32)
        self.condition_index = np.asarray(self.condition_index, np.int32)
        self.estimates = np.asarray(self.estimates, np.float32)
        self.u = np.asarray(self.u, np.float32)
        self.condition_names = [str(c) for c in self.condition_names]
        if self.grid_shape is not None:
            self.grid_shape = tuple(int(n) for n in self.grid_shape)  # type: ignore[assignment]
        self.validate()

    # -- validation (raises only) -----------------------------------------------------------
    def validate(self) -> None:
        """Raise a one-line ValueError if the arrays disagree in shape, hold NaN, or leave the domain."""
        n = len(self.states)
        if self.states.ndim != 2 or self.states.shape[1] != 3:
            raise InputError(f"`states` must be (N, 3) (px, py, theta_deg); got shape {self.states.shape}.")
        if n == 0:
            raise InputError("`states` must hold at least one sample; got 0 rows.")
        shapes = {
            "condition_index": (self.condition_index, (n,)),
            "estimates": (self.estimates, (n, 2)),
            "u": (self.u, (n,)),
        }
        for name, (arr, want) in shapes.items():
            if arr.shape != want:
                raise InputError(f"`{name}` must have shape {want} (one per state); got {arr.shape}.")
        if self.condition.ndim != 2 or len(self.condition) != n:
            raise InputError(f"`condition` must have shape ({n}, k); got {self.condition.shape}.")
        for name in ("states", "u"):
            arr = getattr(self, name)
            if not np.isfinite(arr).all():
                bad = np.argwhere(~np.isfinite(arr.reshape(n, -1)).all(axis=1)).ravel()
                raise InputError(
                    f"`{name}` must be finite; {len(bad)} rows hold NaN or inf (first: row {int(bad[0])})."
                )
        table = self.table  # validates the names
        if self.condition.shape[1] != table.params.shape[1]:
            raise InputError(
                f"`condition` must have {table.params.shape[1]} parameters per row; "
                f"got {self.condition.shape[1]}."
            )
        idx = self.condition_index
        if idx.min() < 0 or idx.max() >= len(table):
            raise InputError(
                f"`condition_index` must index the {len(table)} condition names; "
                f"got values in [{int(idx.min())}, {int(idx.max())}]."
            )
        off = np.abs(self.condition - table.params[idx]).max(axis=1) > 1e-4  # (N,)
        if off.any():
            row = int(np.argmax(off))
            raise InputError(
                f"`condition` rows must equal the parameters of their condition name; row {row} has "
                f"{self.condition[row].tolist()} but {self.condition_names[idx[row]]!r} is "
                f"{table.params[idx[row]].tolist()}."
            )
        self.domain.check(self.states, "states", tol=1e-3)
        if self.grid_shape is not None:
            self._check_grid()

    def _check_grid(self) -> None:
        assert self.grid_shape is not None
        nx, ny, nt = self.grid_shape
        if min(self.grid_shape) < 1 or len(self.grid_shape) != 3:
            raise InputError(f"`grid_shape` must be three counts >= 1; got {self.grid_shape}.")
        c = len(self.condition_names)
        if len(self.states) != c * nx * ny * nt:
            raise InputError(
                f"`grid_shape` {self.grid_shape} with {c} conditions must hold {c * nx * ny * nt} "
                f"samples; got {len(self.states)}."
            )
        want = np.tile(grid_states(self.domain, self.grid_shape), (c, 1))  # (N, 3)
        if np.abs(want - self.states).max() > 1e-4 * max(1.0, float(np.abs(want).max())):
            raise InputError(
                "`states` must lie on the regular grid of `grid_shape` in C order (condition, px, py, "
                "theta); they do not (set `grid_shape=None` for scattered samples)."
            )
        ci = np.repeat(np.arange(c, dtype=np.int32), nx * ny * nt)
        if not np.array_equal(ci, self.condition_index):
            raise InputError("`condition_index` of grid samples must be condition-major (0...0, 1...1, ...).")

    # -- views ------------------------------------------------------------------------------
    @property
    def table(self) -> ConditionTable:
        """The condition table (names, parameter vectors) the rows index."""
        return ConditionTable.of(self.condition_names)

    def __len__(self) -> int:
        return len(self.states)

    def grid_u(self) -> np.ndarray:
        """u on the grid (C, NX, NY, NT) [rad/s]; grid samples only."""
        if self.grid_shape is None:
            raise InputError("`grid_shape` must be set to view u on a grid; got scattered samples.")
        return self.u.reshape(len(self.condition_names), *self.grid_shape)

    def content_hash(self) -> str:
        """SHA-256 of the arrays (their bytes, in schema order) and the condition names."""
        h = hashlib.sha256()
        for name in _NAMES:
            h.update(np.ascontiguousarray(getattr(self, name)).tobytes())
        h.update(json.dumps(self.condition_names).encode())
        return h.hexdigest()

    # -- storage ----------------------------------------------------------------------------
    def save(self, directory: str | Path) -> Path:
        """Write ``samples.npz`` and ``manifest.json`` into ``directory``; returns the directory."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(d / ARRAYS, **{name: getattr(self, name) for name in _NAMES})
        manifest = {
            "schema": SCHEMA,
            "n": len(self),
            "domain": self.domain.to_json(),
            "conditions": self.table.to_json(),
            "grid_shape": list(self.grid_shape) if self.grid_shape is not None else None,
            "config": self.config,
            "code_version": code_version(),
            "sha256": self.content_hash(),
        }
        write_json_atomic(d / MANIFEST, manifest)
        return d

    @classmethod
    def load(cls, directory: str | Path) -> PolicySamples:
        """Read samples written by ``save``; the content hash must match the manifest."""
        d = Path(directory)
        if not (d / MANIFEST).is_file():
            raise MissingInput(f"`directory` must hold policy samples; {d / MANIFEST} is missing.")
        manifest = read_json(d / MANIFEST, "policy-samples manifest")
        if manifest.get("schema") != SCHEMA:
            raise InputError(
                f"`schema` of {d / MANIFEST} must be {SCHEMA!r}; got {manifest.get('schema')!r}."
            )
        with np.load(d / ARRAYS, allow_pickle=False) as z:
            arrays = {k: z[k] for k in _NAMES}
        grid = manifest.get("grid_shape")
        out = cls(
            **arrays,
            condition_names=list(manifest["conditions"]["names"]),
            domain=Domain.from_json(manifest["domain"]),
            grid_shape=tuple(grid) if grid is not None else None,  # type: ignore[arg-type]
            config=manifest.get("config", {}),
        )
        if out.content_hash() != manifest["sha256"]:
            raise InputError(
                f"`sha256` of {d / MANIFEST} must match the arrays in {d / ARRAYS}; they differ (corrupt copy?)."
            )
        return out


def grid_axes(domain: Domain, grid: Sequence[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The node coordinates (px (NX,), py (NY,), theta (NT,)) of a regular grid over ``domain``.

    An axis of one node sits at the middle of its range.
    """
    if len(grid) != 3 or min(int(g) for g in grid) < 1:
        raise InputError(f"`grid` must be three counts (NX, NY, NT) >= 1; got {tuple(grid)}.")
    lo, hi = domain.lower, domain.upper
    return tuple(  # type: ignore[return-value]
        np.linspace(lo[i], hi[i], int(grid[i])) if int(grid[i]) > 1 else np.array([(lo[i] + hi[i]) / 2])
        for i in range(3)
    )


def grid_states(domain: Domain, grid: Sequence[int]) -> np.ndarray:
    """The nodes of a regular grid as states (NX * NY * NT, 3) in C order (px, py, theta)."""
    axes = grid_axes(domain, grid)
    mesh = np.meshgrid(*axes, indexing="ij")  # 3 x (NX, NY, NT)
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


def _policy_name(policy: Any) -> str:
    return str(getattr(policy, "__name__", type(policy).__name__))


def evaluate(policy: Callable[..., Any], states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(u (N,) [rad/s], estimates (N, 2))`` of a state policy (one that needs no images) at states (N, 3).

    Uses ``policy.act`` for the estimates when there is one; the estimates are NaN otherwise.
    """
    if bool(getattr(policy, "needs_images", True)):
        raise InputError(
            f"`policy` must be a state policy (needs_images False) to be sampled without rendering; "
            f"got {_policy_name(policy)} which needs images."
        )
    x = np.asarray(states, np.float64)
    act = getattr(policy, "act", None)
    if act is not None:
        u, est = act(x.copy(), None)
        est = np.asarray(est, np.float64).reshape(len(x), 2)
    else:
        u = policy(x.copy(), None)
        est = np.full((len(x), 2), np.nan)
    u = np.asarray(u, np.float64).reshape(-1) if np.ndim(u) else np.full(len(x), float(u))
    if u.shape != (len(x),):
        raise InputError(f"`policy` must return {len(x)} yaw rates; got shape {u.shape}.")
    return u, est


def sample_state_policy(
    policy: Callable[..., Any],
    runway: str,
    conditions: Sequence[str],
    grid: tuple[int, int, int] = (61, 5, 61),
    py_range: tuple[float, float] = PY_RANGE_M,
    theta_range: tuple[float, float] = THETA_RANGE_DEG,
    horizon_s: float = 10.0,
) -> PolicySamples:
    """Evaluate a state policy ``u = pi(x)`` (no rendering) on a regular grid per condition.

    The grid spans ``px in [-X, X]`` (X of the runway), ``py in py_range`` [m] (to 300 m by
    default: aircraft starting at py = 250 travel up to ``v T = 50`` m within ``T``) and
    ``theta in theta_range`` [deg]. A state policy ignores ``d``, so every condition gets the
    same ``u``; the samples still carry one block per condition, as a vision policy's would.
    """
    domain = Domain.of_runway(runway, py_range, theta_range, horizon_s)
    table = ConditionTable.of(conditions)
    nodes = grid_states(domain, grid)  # (M, 3)
    u, est = evaluate(policy, nodes)  # (M,), (M, 2)
    c = len(table)
    return PolicySamples(
        states=np.tile(nodes, (c, 1)),
        condition=np.repeat(table.params, len(nodes), axis=0),
        condition_names=list(table.names),
        condition_index=np.repeat(np.arange(c), len(nodes)),
        estimates=np.tile(est, (c, 1)),
        u=np.tile(u, c),
        domain=domain,
        grid_shape=tuple(int(g) for g in grid),  # type: ignore[arg-type]
        config={
            "policy": _policy_name(policy),
            "source": "sample_state_policy",
            "grid": list(grid),
            "py_range_m": list(py_range),
            "theta_range_deg": list(theta_range),
        },
    )
