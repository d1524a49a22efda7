"""Policy samples of a vision policy: render the grid per condition, run the controller, keep the samples.

By default the renders live only in memory (``reachability.policy_blocks``: resumable blocks on
the executors, progress shown) and ``OUT/samples`` keeps what the tube needs: states, conditions,
the controller's estimates and ``u`` (~60 bytes a sample, against ~150 KB a stored 360x200 render).
``images="all"`` also keeps every render as an image dataset (``OUT/images``, the render stage's
resumable layout); ``images=k`` keeps the renders of ``k`` seeded grid states under every condition
(a gallery or mining pool). The renders are deterministic, so a later reader re-renders what it
needs from the states (``samples.config["render"]`` is the dataset config that makes them).
The row order is the dataset's (condition-major, then px, py, theta), the schema's grid order.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
from airsim.infra import defaults
from airsim.infra.errors import InputError
from reachability.condition_design import ConditionRange
from reachability.domain import PY_RANGE_M, THETA_RANGE_DEG, Domain
from reachability.samples import PolicySamples, grid_states, sample_state_policy

STATE_POLICIES = ("true", "gps")
IMAGES_KEPT = ("none", "all")  # or an integer: the renders of that many seeded grid states
GALLERY_STATES = "images_states.npy"  # beside OUT/images when it holds a subset: the states it shows


def images_option(images: str | int, n_states: int) -> str | int:
    """``images`` checked: ``"none"``, ``"all"`` or a count 1..``n_states`` of grid states (an int, or its digits)."""
    if isinstance(images, str) and images.isdigit():
        images = int(images)
    if isinstance(images, int) and not isinstance(images, bool) and 1 <= images <= n_states:
        return images
    if images in IMAGES_KEPT:
        return images
    raise InputError(
        f"`images` must be 'none', 'all' or a number of grid states 1..{n_states} whose renders are kept; "
        f"got {images!r}."
    )


def grid_config(
    runway: str,
    conditions: Sequence[str],
    grid: tuple[int, int, int],
    py_range: tuple[float, float] = PY_RANGE_M,
    theta_range: tuple[float, float] = THETA_RANGE_DEG,
    resolution: tuple[int, int] = defaults.RESOLUTION,
) -> DatasetConfig:
    """The image dataset of a policy sampling: the grid under every condition (its renders, stored or not)."""
    return DatasetConfig(
        runways=(runway,),
        conditions=tuple(conditions),
        states=StatesSpec(mode="grid", grid=grid, py_range_m=py_range, theta_range_deg=theta_range),
        resolution=resolution,
    )


def sample_policy(
    controller: str | Path,
    runway: str,
    conditions: Sequence[str],
    out: str | Path,
    *,
    grid: tuple[int, int, int] = (31, 21, 31),
    py_range: tuple[float, float] = PY_RANGE_M,
    theta_range: tuple[float, float] = THETA_RANGE_DEG,
    resolution: tuple[int, int] = defaults.RESOLUTION,
    images: str | int = "none",
    seed: int = 0,
    workers: int = defaults.WORKERS,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
    condition_range: ConditionRange | None = None,
) -> PolicySamples:
    """Samples of ``controller`` (``true``, ``gps`` or a saved TaxiNet) on a grid per condition, saved to ``OUT/samples``.

    ``condition_range``: instead of ``conditions`` (pass none), the points of a seeded design over a
    box of hours and clouds (``reachability.condition_design``), recorded in ``config["condition_range"]``.

    ``images``: which renders are kept in ``OUT/images`` (``none``, ``all``, or a count of grid
    states chosen with ``seed``). Work already done is resumed (blocks, or a kept dataset's units);
    ``overwrite`` replaces a kept dataset that belongs to another config.
    """
    out = Path(out)
    if condition_range is not None:
        if len(conditions):
            raise InputError(
                f"`conditions` must be empty with a condition range (its design names them); got {list(conditions)}."
            )
        conditions = condition_range.names()
    design = {} if condition_range is None else {"condition_range": condition_range.to_json()}
    if min(grid) < 2:
        raise InputError(
            f"`grid` counts must all be >= 2 for policy samples; got {','.join(map(str, grid))}."
        )
    if str(controller) in STATE_POLICIES:
        from airsim.loop.jobs import make_policy

        samples = sample_state_policy(
            make_policy(str(controller)), runway, list(conditions), grid, py_range, theta_range
        )
        samples.config.update(design)
        samples.save(out / "samples")
        return samples
    from airsim.taxinet import load

    kept = images_option(images, int(np.prod(grid)))
    load(controller)  # fail on a bad path before rendering anything
    cfg = grid_config(runway, conditions, grid, py_range, theta_range, resolution)
    run = {"workers": workers, "executor": executor, "address": address, "progress": progress}
    if kept == "all":
        render_dataset(cfg, out / "images", overwrite=overwrite, **run)  # type: ignore[arg-type]
        samples = samples_of_images(controller, out / "images", grid, py_range, theta_range)
    else:
        from reachability.policy_blocks import PARTIAL, estimate_grid

        est, _ = estimate_grid(cfg, controller, out / PARTIAL, **run)  # type: ignore[arg-type]
        samples = samples_of_estimates(controller, cfg, est)
        if isinstance(kept, int):
            keep_subset(cfg, kept, seed, out, overwrite=overwrite, **run)  # type: ignore[arg-type]
            samples.config.update(images=str(out / "images"), images_kept=kept, images_seed=seed)
    samples.config.update(design)
    samples.save(out / "samples")
    if kept != "all":
        from reachability.policy_blocks import PARTIAL

        shutil.rmtree(out / PARTIAL, ignore_errors=True)  # the samples hold the blocks now
    return samples


def resample_policy(
    controller: str | Path,
    samples: PolicySamples,
    work: str | Path | None = None,
    *,
    workers: int = defaults.WORKERS,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
) -> PolicySamples:
    """Samples of another saved controller at ``samples``' states (e.g. a retrained one): on their kept
    renders where every one was kept, else rendered again in memory (resumable in ``work``, if given)."""
    grid, dom = samples.grid_shape, samples.domain
    images = samples.config.get("images")
    if samples.config.get("images_kept", "all") == "all" and images and Path(images).is_dir():
        assert grid is not None, "a kept grid dataset is a grid sampling"
        return samples_of_images(controller, images, grid, dom.py_range_m, dom.theta_range_deg)
    if "render" not in samples.config:
        raise InputError(
            "`samples` must keep their renders or the config that renders them (`config['render']`); "
            f"got neither (images: {images!r})."
        )
    import tempfile

    from reachability.policy_blocks import estimate_grid

    cfg = DatasetConfig.model_validate(samples.config["render"])
    run = {"workers": workers, "executor": executor, "address": address, "progress": progress}
    with tempfile.TemporaryDirectory(prefix="blocks-") as tmp:
        est, _ = estimate_grid(cfg, controller, Path(work or tmp), **run)  # type: ignore[arg-type]
    if work is not None:
        shutil.rmtree(work, ignore_errors=True)  # done: the caller saves the samples
    return samples_of_estimates(controller, cfg, est)


def samples_of_estimates(controller: str | Path, cfg: DatasetConfig, est: np.ndarray) -> PolicySamples:
    """Policy samples of a saved controller from its estimates (N, 2) over ``cfg``'s rows, as the dataset orders them."""
    from airsim.datasets import layout
    from airsim.datasets.config import Plan
    from airsim.taxinet import load, p_control

    plan = Plan(cfg)
    rows = layout.row_values(plan)
    st = cfg.states
    return PolicySamples(
        states=rows["state"],
        condition=rows["condition"],
        condition_names=list(cfg.conditions),
        condition_index=rows["condition_index"],
        estimates=est,
        u=p_control(est),
        domain=Domain.of_runway(cfg.runways[0], st.py_range_m, st.theta_range_deg),
        grid_shape=st.grid,
        config={
            "policy": str(controller),
            "source": "sample_policy",
            "images": None,
            "images_kept": "none",
            "images_digest": plan.digest(),
            "render": cfg.model_dump(mode="json"),
            "controller_card": dict(load(controller).card.get("metrics", {})),
        },
    )


def keep_subset(
    cfg: DatasetConfig, k: int, seed: int, out: Path, *, overwrite: bool = False, **run: object
) -> Path:
    """Render ``k`` grid states of ``cfg`` (a seeded choice, in grid order) under every condition into ``OUT/images``."""
    from airsim.datasets.config import Plan

    nodes = Plan(cfg).states[0]  # (M, 3) float32, the grid in C order
    pick = np.sort(np.random.default_rng(seed).choice(len(nodes), size=k, replace=False))
    out.mkdir(parents=True, exist_ok=True)
    path = out / GALLERY_STATES
    np.save(path, nodes[pick])
    sub = cfg.model_copy(update={"states": StatesSpec(mode="file", file=str(path.resolve()))})
    render_dataset(sub, out / "images", overwrite=overwrite, **run)  # type: ignore[arg-type]
    return out / "images"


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
            "images_kept": "all",
            "images_digest": ds.manifest["digest"],
            "render": ds.manifest["config"],
            "controller_card": dict(ctrl.card.get("metrics", {})),
        },
    )
