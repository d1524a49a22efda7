"""Policy samples of a vision policy: render the grid through the dataset machinery, run the controller.

The images are a resumable dataset (``OUT/images``: units, executors, progress, manifest);
the controller's estimates and ``u`` over it become ``OUT/samples`` in the policy-samples
schema. The grid and row order are the dataset's (condition-major, then px, py, theta), which
is the schema's grid order, so the solvers read them directly.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
from airsim.errors import InputError
from reachability.domain import PY_RANGE_M, THETA_RANGE_DEG, Domain
from reachability.samples import PolicySamples, grid_states, sample_state_policy

STATE_POLICIES = ("true", "gps")


def sample_policy(
    controller: str | Path,
    runway: str,
    conditions: Sequence[str],
    out: str | Path,
    *,
    grid: tuple[int, int, int] = (31, 21, 31),
    py_range: tuple[float, float] = PY_RANGE_M,
    theta_range: tuple[float, float] = THETA_RANGE_DEG,
    resolution: tuple[int, int] = (360, 200),
    workers: int = 2,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> PolicySamples:
    """Samples of ``controller`` (``true``, ``gps`` or a saved TaxiNet) on a grid per condition, saved to ``OUT/samples``.

    Renders already in ``OUT/images`` are resumed; ``overwrite`` replaces them when they belong to another config.
    """
    out = Path(out)
    if min(grid) < 2:
        raise InputError(
            f"`grid` counts must all be >= 2 for policy samples; got {','.join(map(str, grid))}."
        )
    if str(controller) in STATE_POLICIES:
        from airsim.rollout_jobs import make_policy

        samples = sample_state_policy(
            make_policy(str(controller)), runway, list(conditions), grid, py_range, theta_range
        )
        samples.save(out / "samples")
        return samples
    from airsim.taxinet import load

    load(controller)  # fail on a bad path before rendering anything
    cfg = DatasetConfig(
        runways=(runway,),
        conditions=tuple(conditions),
        states=StatesSpec(mode="grid", grid=grid, py_range_m=py_range, theta_range_deg=theta_range),
        resolution=resolution,
    )
    render_dataset(
        cfg,
        out / "images",
        workers=workers,
        executor=executor,
        address=address,
        progress=progress,
        overwrite=overwrite,
    )
    samples = samples_of_images(controller, out / "images", grid, py_range, theta_range)
    samples.save(out / "samples")
    return samples


def samples_of_images(
    controller: str | Path,
    images: str | Path,
    grid: tuple[int, int, int],
    py_range: tuple[float, float] = PY_RANGE_M,
    theta_range: tuple[float, float] = THETA_RANGE_DEG,
) -> PolicySamples:
    """Policy samples of a saved controller on grid renders already on disk (e.g. a retrained controller
    on the renders its parent was sampled on: no rendering)."""
    from airsim.taxinet import load, p_control

    ctrl = load(controller)
    ds = Dataset(images)
    if len(ds.runways) != 1:
        raise InputError(f"`images` must show one runway; {images} holds {', '.join(ds.runways)}.")
    est = np.concatenate([ctrl.estimate(b.images) for b in ds.batches(512)])  # (N, 2), dataset row order
    domain = Domain.of_runway(ds.runways[0], py_range, theta_range)
    nodes = grid_states(domain, grid)  # (M, 3)
    if len(ds) != len(nodes) * len(ds.conditions) or not np.allclose(
        ds.state[: len(nodes)], nodes, atol=1e-3
    ):
        raise InputError(f"`images` at {images} are not the {'x'.join(map(str, grid))} grid of the domain.")
    return PolicySamples(
        states=ds.state,
        condition=ds.condition,
        condition_names=list(ds.conditions),
        condition_index=ds.condition_index,
        estimates=est,
        u=p_control(est),
        domain=domain,
        grid_shape=grid,
        config={
            "policy": str(controller),
            "source": "sample_policy",
            "images": str(images),
            "images_digest": ds.manifest["digest"],
            "controller_card": dict(ctrl.card.get("metrics", {})),
        },
    )
