"""Commands of reachability: `policy sample` (the policy samples a tube is trained on) and `tube train/slice/volume/compare/verify` (`workbench reach` is its deprecated alias)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.table import Table

from airsim.infra import defaults
from airsim.infra.errors import InputError
from tools.cli.app import MARKUP, Chosen, Default, add_deprecated_name, app, at_least, console
from tools.cli.sim import parse_counts

if TYPE_CHECKING:
    from reachability import ReachableSet
    from reachability.verify import Verification

policy_app = typer.Typer(
    no_args_is_help=True, rich_markup_mode=MARKUP, help="Sample a policy for the reachability solvers."
)
app.add_typer(policy_app, name="policy")


@policy_app.command("sample")
def policy_sample(
    controller: str = typer.Option(..., "--controller", help="true | gps | a saved controller path"),
    runway: str = typer.Option(defaults.RUNWAY, "--runway"),
    conditions: str = typer.Option("all", "--conditions", help="'all' or a comma list"),
    condition_range: str = typer.Option(
        None,
        "--condition-range",
        help="instead of --conditions: a seeded Sobol design over a box, 'hour=17-21,cloud=0-1,n=12,seed=0'",
    ),
    grid: str = typer.Option("31,21,31", "--grid", help="grid counts along px,py,theta"),
    out: Path = typer.Option(..., "--out", help="folder: OUT/samples (and OUT/images: the renders kept)"),
    resolution: str = typer.Option(defaults.RESOLUTION_TEXT, "--resolution"),
    images: str = typer.Option(
        "none",
        "--images",
        help="renders kept in OUT/images: none | all | N (N seeded grid states, every condition)",
    ),
    seed: int = typer.Option(0, "--seed", help="seed of the grid states an N of --images keeps"),
    workers: int = typer.Option(defaults.WORKERS, "--workers"),
    executor: str = typer.Option("local", "--executor", help="local | ray"),
    address: str = typer.Option(None, "--address"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace renders made with another config"),
) -> None:
    """Render a grid per condition, run the controller, store (x, d, estimates, u) as policy samples (renders: --images)."""
    from airsim.camera.config import parse_resolution
    from airsim.infra.outputs import claim_output
    from airsim.world.conditions import parse_list
    from reachability.condition_design import parse_range
    from reachability.policy_blocks import PARTIAL
    from reachability.vision_samples import GALLERY_STATES, sample_policy

    design = parse_range(condition_range) if condition_range else None
    claim_output(out, "policy samples folder", allowed=("images", "samples", PARTIAL, GALLERY_STATES))
    s = sample_policy(
        controller,
        runway,
        [] if design else parse_list(conditions),
        out,
        condition_range=design,
        grid=parse_counts(grid),
        resolution=parse_resolution(resolution),
        images=images,
        seed=seed,
        workers=workers,
        executor=executor,
        address=address,
        overwrite=overwrite,
    )
    console.print(
        f"{len(s)} policy samples over {len(s.condition_names)} condition(s): {Path(out) / 'samples'}"
    )


def _preset(field: str) -> Chosen:
    """The default of a `tube train` option: the value of ``field`` in the chosen `--preset`."""

    def values() -> dict[str, object]:
        from reachability.nrt_config import PRESETS, TrainConfig

        return {name: getattr(TrainConfig.preset(name), field) for name in PRESETS}

    return Chosen("--preset", values)


tube_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=MARKUP,
    help="Neural reachable tubes: train, slice, volume, compare, verify.",
)
app.add_typer(tube_app, name="tube")


add_deprecated_name(tube_app, "reach", "tube")


@tube_app.command("train")
def tube_train(
    samples: Path = typer.Option(
        ..., "--samples", help="policy samples folder (workbench policy sample .../samples)"
    ),
    out: Path = typer.Option(..., "--out", help="tube folder (model.pt, card.json, checkpoints/)"),
    preset: str = typer.Option(
        "cpu", "--preset", help="fast | cpu | paper-cpu | paper: a named NRT scale (docs/paper-scale.md)"
    ),
    hidden: int = typer.Option(_preset("hidden"), "--hidden", help="units per layer"),
    layers: int = typer.Option(_preset("layers"), "--layers", help="hidden layers"),
    iterations: int = typer.Option(_preset("iterations"), "--iterations", help="Adam steps"),
    points: int = typer.Option(_preset("points"), "--points", help="collocation points per step"),
    supervise_points: int = typer.Option(
        _preset("supervise_points"),
        "--supervise",
        help="rollout-supervised points per step (0: HJB-VI residual only)",
    ),
    lr: float = typer.Option(_preset("lr"), "--lr", help="Adam learning rate"),
    seed: int = typer.Option(0, "--seed"),
    device: str = typer.Option("cpu", "--device", help="cpu | cuda"),
    resume: bool = typer.Option(True, "--resume/--fresh", help="continue from the last checkpoint in --out"),
) -> None:
    """Train the DeepReach NRT of sampled policy (exact-boundary form, time curriculum, checkpoints)."""
    from airsim.infra.outputs import claim_output
    from reachability import PolicySamples, TrainConfig, train

    claim_output(out, "tube", allowed=("checkpoints", "*.tmp"))
    cfg = TrainConfig.preset(
        preset,
        hidden=hidden,
        layers=layers,
        iterations=iterations,
        points=points,
        supervise_points=supervise_points,
        lr=lr,
        seed=seed,
        device=device,
    )
    tube = train(PolicySamples.load(samples), cfg, out=out, resume=resume)
    for c in tube.table.names:
        console.print(
            f"{c}: {100 * tube.volume_safe_start(c):.2f}% of the initially safe states leave the runway"
        )
    console.print(f"tube: {out}")


@tube_app.command("slice")
def tube_slice(
    tube: Path = typer.Argument(..., help="tube folder"),
    py: float = typer.Option(
        Default("reachability.domain", "SLICE_PY_M"),
        "--py",
        help="down-track position of the slice [m] (the paper's)",
    ),
    condition: str = typer.Option(
        None,
        "--condition",
        help="a condition of the tube, or any point of its condition box 'hour=18.6,cloud=0.4' (default: all)",
    ),
    png: Path = typer.Option(..., "--png"),
) -> None:
    """A PNG of V over (px, theta) at one py, per condition (red inside the tube)."""
    from reachability import Tube
    from tools.figures import slices_png

    t = Tube.load(tube)
    if condition:
        t.check_condition(condition)  # one line naming the tube's conditions and box
    conds = [condition] if condition else list(t.table.names)
    console.print(f"slice: {slices_png({'NRT': t}, conds, png, py=py)}")


@tube_app.command("volume")
def tube_volume(tube: Path = typer.Argument(..., help="tube folder")) -> None:
    """Tube volume per condition: share of the domain, and of the initially safe states."""
    from reachability import Tube

    t = Tube.load(tube)
    table = Table(title=f"volume of {tube}")
    for col in ("condition", "domain [%]", "safe starts |px| < B [%]"):
        table.add_column(col)
    for c in t.table.names:
        table.add_row(c, f"{100 * t.volume(c):.2f}", f"{100 * t.volume_safe_start(c):.2f}")
    console.print(table)


@tube_app.command("compare")
def tube_compare(
    tube: Path = typer.Argument(..., help="tube folder"),
    samples: Path = typer.Option(..., "--samples", help="the policy samples the tube was trained on"),
    grid: str = typer.Option("121,9,121", "--grid", help="grid reference nodes along px,py,theta"),
) -> None:
    """The tube against the exact reference (the samples' closed loop simulated) and the grid reference."""
    from reachability import PolicySamples, Tube, flow_brt, grid_brt

    t, s = Tube.load(tube), PolicySamples.load(samples)
    refs = {"exact": flow_brt(s), "grid": grid_brt(s, shape=parse_counts(grid))}
    table = Table(title=f"{tube} against the references of {samples} (safe starts |px| < B)")
    for col in (
        "condition",
        "NRT [%]",
        "exact [%]",
        "IoU vs exact",
        "false-safe vs exact [%]",
        "IoU vs grid",
    ):
        table.add_column(col)
    for c in t.table.names:
        on_exact, on_grid = t.compare(refs["exact"], c), t.compare(refs["grid"], c)
        table.add_row(
            c,
            f"{100 * on_exact['volume']:.2f}",
            f"{100 * on_exact['volume_reference']:.2f}",
            f"{on_exact['iou']:.3f}",
            f"{100 * on_exact['false_safe']:.2f}",
            f"{on_grid['iou']:.3f}",
        )
    console.print(table)


@tube_app.command("verify")
def tube_verify(
    tube: Path = typer.Argument(..., help="tube folder"),
    controller: str = typer.Option(
        ..., "--controller", help="the policy the tube is of: true | gps | a saved controller"
    ),
    n: int = typer.Option(1000, "--n", help="rollouts per condition"),
    seed: int = typer.Option(0, "--seed"),
    sampling: str = typer.Option(
        "safe-start",
        "--sampling",
        help="safe-start (uniform over |px| < B, py 100-250 m: the truth) | domain | tube-safe "
        "(starts only where the tube says safe)",
    ),
    calibrate: int = typer.Option(
        0,
        "--calibrate",
        help="first this many tube-safe rollouts (seed + 1) choose each condition's level delta; "
        "then the n rollouts verify {V > delta}",
    ),
    samples: Path = typer.Option(
        None, "--samples", help="policy samples: score their exact reference on the same rollouts"
    ),
    also: list[Path] = typer.Option(
        [], "--also", help="another tube folder of the runway to score on the same rollouts (repeatable)"
    ),
    workers: int = typer.Option(0, "--workers", help="processes a saved controller's rollouts run on"),
    save: Path = typer.Option(None, "--save", help="folder to keep the rollouts and their checks in"),
) -> None:
    """Closed-loop rollouts (rendering every step) against the tube: IoU with the failed starts,
    false-safe and false-unsafe rates with 95% Clopper-Pearson intervals."""
    from airsim.loop.jobs import make_policy
    from airsim.taxinet.controller import NAMED_POLICIES
    from reachability import Tube, verify
    from reachability.verify import rescore

    _check_verify_inputs(n, workers, sampling, calibrate, save)
    t: ReachableSet = Tube.load(tube)
    others = _other_tubes(t, samples, also)
    policy = make_policy(controller, seed)
    runner = policy if controller in NAMED_POLICIES else controller  # a saved controller runs on workers
    if calibrate:
        t = _at_calibrated_levels(t, policy, calibrate, seed)
    ver = verify(t, runner, n=n, seed=seed, progress=True, sampling=sampling, workers=workers)  # type: ignore[arg-type]
    if save is not None:
        ver.save(save)
    name = "tube at levels" if calibrate else "tube"
    if calibrate:
        console.print(f"verifying {{V > level}}, the levels from {calibrate} other tube-safe rollouts")
    scored: dict[str, Verification] = {k: rescore(o, ver) for k, o in others.items()}
    scored[name] = ver
    _print_verification(ver, scored)


def _check_verify_inputs(n: int, workers: int, sampling: str, calibrate: int, save: Path | None) -> None:
    """Every input of ``tube verify`` checked before the first rollout (``--save`` claimed)."""
    from airsim.infra.outputs import claim_output
    from reachability.verify import SAMPLINGS

    if calibrate < 0:
        raise InputError(f"`--calibrate` must be >= 0 rollouts per condition; got {calibrate}.")
    at_least(n=(n, 1), workers=(workers, 0))  # every input checked before the first rollout
    if sampling not in SAMPLINGS:
        raise InputError(f"`--sampling` must be one of {', '.join(SAMPLINGS)}; got {sampling!r}.")
    if save is not None:
        claim_output(save, "verification", option="--save", allowed=("rollouts.npz", "verification.json"))


def _other_tubes(t: ReachableSet, samples: Path | None, also: list[Path]) -> dict[str, ReachableSet]:
    """The tubes scored on the same rollouts (``--samples``' exact reference as ``exact``, each ``--also`` by its
    folder's name), checked to be of ``t``'s runway and to hold its conditions."""
    from reachability import PolicySamples, Tube, flow_brt

    others: dict[str, ReachableSet] = {}
    if samples is not None:
        others["exact"] = flow_brt(PolicySamples.load(samples))
    for p in also:
        others[p.name] = Tube.load(p)
    for key, o in others.items():  # scored after the rollouts: checked before them
        if o.domain.runway != t.domain.runway:
            raise InputError(
                f"`--also`/`--samples` {key} must be of the tube's runway {t.domain.runway!r}; "
                f"got {o.domain.runway!r}."
            )
        for c in t.table.names:
            o.table.index(c)  # one line listing its conditions if it lacks one of the tube's
    return others


def _at_calibrated_levels(t: ReachableSet, policy: Any, calibrate: int, seed: int) -> ReachableSet:
    """``t`` at each condition's level, chosen by ``calibrate`` tube-safe rollouts (seed + 1); the levels printed."""
    from reachability import calibrated_levels, verify

    cal = verify(t, policy, n=calibrate, seed=seed + 1, progress=True, sampling="tube-safe")
    level = calibrated_levels(cal)
    shown = ", ".join(f"{c} {v:.3f}" for c, v in level.items())
    console.print(f"levels (m) from {calibrate} tube-safe rollouts (seed {seed + 1}): {shown}")
    return t.at_level(level)


def _print_verification(ver: Verification, scored: dict[str, Verification]) -> None:
    """The compact truth table of every scored tube, each condition's delta, and the rollout rate."""
    from tools.truth import COMPACT_HEADERS, compact_row, title

    table = Table(title=title(ver))
    for col in COMPACT_HEADERS:
        table.add_column(col)
    for c in ver.checks:
        for key, v in scored.items():
            table.add_row(*compact_row(c, key, v.checks[c]))
    console.print(table)
    deltas = ", ".join(f"{c} {'-' if k.delta is None else f'{k.delta:.3f}'}" for c, k in ver.checks.items())
    console.print(f"delta in m (the largest V of a failed start): {deltas}")
    console.print(
        f"{ver.rollouts_per_second():.1f} rollouts/s on {max(ver.meta.get('workers', 0), 1)} process(es)"
    )
