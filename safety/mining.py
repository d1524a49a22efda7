"""Failure states mined from a tube and rendered: the raw material of incremental retraining.

States are drawn uniformly over the domain (initially safe ``|px| < B`` by default) and kept
where the tube says the closed loop fails; each condition's states become one image dataset.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from airsim.datasets import DatasetConfig, StatesSpec, render_dataset
from airsim.infra import defaults
from airsim.infra.errors import InputError
from reachability.tube import Tube

MAX_DRAWS = 2_000_000  # uniform draws per condition before a too-small tube region is an error
_BATCH = 65_536  # draws per tube query


def _range(name: str, given: Sequence[float] | None, domain: tuple[float, float]) -> tuple[float, float]:
    """``given`` (default the domain's), checked to lie inside the domain's range."""
    if given is None:
        return domain
    lo, hi = float(given[0]), float(given[1])
    if not domain[0] <= lo < hi <= domain[1]:
        raise InputError(
            f"`{name}` must be (min, max) with min < max inside the tube's ({domain[0]:g}, {domain[1]:g}); "
            f"got ({lo:g}, {hi:g})."
        )
    return lo, hi


def mine_failure_states(
    tube: Tube,
    conditions: Sequence[str],
    n: int,
    seed: int | Sequence[int] = 0,
    safe_start: bool = True,
    max_draws: int = MAX_DRAWS,
    *,
    py_range_m: Sequence[float] | None = None,
    theta_range_deg: Sequence[float] | None = None,
) -> dict[str, np.ndarray]:
    """``n`` states (n, 3) per condition in the tube, uniform over its domain (``|px| < B`` if ``safe_start``).

    Seeded rejection sampling in batches; each condition draws from its own stream
    ``(*seed, crc32(condition))``, so its states do not depend on the other conditions asked.
    ``py_range_m`` / ``theta_range_deg`` narrow the box (default: the tube's domain).
    """
    if n < 1:
        raise InputError(f"`n` must be >= 1; got {n}.")
    if max_draws < n:
        raise InputError(f"`max_draws` must be >= n = {n}; got {max_draws}.")
    dom = tube.domain
    B = dom.half_width_m
    half = B if safe_start else dom.domain_half_width_m
    py = _range("py_range_m", py_range_m, dom.py_range_m)
    th = _range("theta_range_deg", theta_range_deg, dom.theta_range_deg)
    lo, hi = np.array([-half, py[0], th[0]]), np.array([half, py[1], th[1]])
    box = f"px in [-{half:g}, {half:g}], py in [{py[0]:g}, {py[1]:g}], theta in [{th[0]:g}, {th[1]:g}]"
    out: dict[str, np.ndarray] = {}
    for c in conditions:
        check_condition(tube, c)
        rng = np.random.default_rng([*np.atleast_1d(seed).tolist(), zlib.crc32(c.encode())])
        found: list[np.ndarray] = []
        n_found = drawn = 0
        while n_found < n and drawn < max_draws:
            x = rng.uniform(lo, hi, size=(min(_BATCH, max_draws - drawn), 3))  # (k, 3)
            drawn += len(x)
            keep = tube.contains(x, c) & ((np.abs(x[:, 0]) < B) | (not safe_start))  # (k,)
            found.append(x[keep])
            n_found += int(keep.sum())
        if n_found < n:
            raise InputError(
                f"`n` = {n} failure states is more than condition {c!r} gives: its tube region covers "
                f"{100 * n_found / drawn:.3g}% of {box} ({n_found} found in {drawn} draws); "
                "lower `n` or raise `max_draws`."
            )
        out[c] = np.concatenate(found)[:n]
    return out


def check_condition(tube: Tube, condition: str) -> None:
    """Raise a one-line error if ``tube`` has no ``condition`` (before anything is drawn or written)."""
    try:
        tube.table.index(condition)
    except ValueError:
        raise InputError(
            f"`conditions` must be among the tube's ({', '.join(tube.conditions)}); got {condition!r}."
        ) from None


def _write_states(path: Path, states: np.ndarray, overwrite: bool) -> None:
    """Write ``states`` to ``path`` (.npy) unless it already holds them; other states there need ``overwrite``."""
    if path.exists():
        if np.array_equal(np.load(path, allow_pickle=False), states):
            return
        if not overwrite:
            raise InputError(
                f"{path} holds other mined states (another tube, seed or n); "
                "use overwrite (--overwrite) to replace them, or another output folder."
            )
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        np.save(f, states)
    tmp.replace(path)


POOL_FROM = 1000  # states of a condition from which the render goes to worker processes (~3 ms an image here)


def render_mined(
    states_by_condition: Mapping[str, np.ndarray],
    runway: str,
    out: str | Path,
    resolution: tuple[int, int] = defaults.RESOLUTION,
    workers: int = defaults.WORKERS,
    *,
    executor: str = "local",
    address: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> dict[str, Path]:
    """Render each condition's states as an image dataset ``out/<condition>/`` (states: ``out/<condition>.npy``).

    Resumable like every render: a rerun with the same states renders only what is missing. Fewer
    than ``POOL_FROM`` states render in this process: a pool's start-up would cost more than it saves.
    """
    root = Path(out).resolve()
    root.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for c, states in states_by_condition.items():
        x = np.asarray(states, np.float32)
        if x.ndim != 2 or x.shape[1] != 3 or len(x) == 0:
            raise InputError(f"states of {c!r} must be (N >= 1, 3) rows of px,py,theta; got shape {x.shape}.")
        file = root / f"{c}.npy"
        _write_states(file, x, overwrite)
        cfg = DatasetConfig(
            runways=(runway,),
            conditions=(c,),
            states=StatesSpec(mode="file", file=str(file)),
            resolution=resolution,
        )
        render_dataset(
            cfg,
            root / c,
            workers=workers if executor != "local" or len(x) >= POOL_FROM else 0,
            executor=executor,
            address=address,
            overwrite=overwrite,
            progress=progress,
        )
        paths[c] = root / c
    return paths
