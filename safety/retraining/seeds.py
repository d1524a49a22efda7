"""Retraining over seeds: each seed's rounds of mining and fine-tuning, their NRTs, and the baseline NRTs.

Seed ``s`` varies the mined sample, the fine-tuning's shuffle and the NRT (``safety.retrain``);
the original controller's NRT is trained again with every seed, so each seed's tube change is
against the same seed's baseline. Every NRT is trained as the tube's (``config_of``, with the
stage's changes), and the tube's own NRT serves as the baseline of its seed when those changes
leave its config as it was (else that baseline is trained too). Layout under ``out``: the
first seed's first round in ``out`` itself, seed ``s`` in ``out/seed<s>/``, round ``k`` in
``.../round<k>/``, the baselines in ``out/baseline/seed<s>/``. A round's NRTs train two at a time
on worker processes of one torch thread each (23 s one at two threads, 29 s at one, on 2 cores); one
left over from the pool's whole waves trains here on every thread.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from reachability import PolicySamples, Tube
from safety.retraining.config import RetrainingConfig


@dataclass
class Retrained:
    """One seed's round of retraining: the controller, its samples and NRT, where they are, what it took."""

    seed: int
    round: int
    model: Path
    card: dict[str, Any]
    samples: PolicySamples
    tube: Tube
    out: Path
    seconds: float  # mining, rendering and fine-tuning


def round_dir(out: Path, cfg: RetrainingConfig, seed: int, k: int) -> Path:
    """Where round ``k`` of ``seed`` lives: ``out`` (the first seed's first round), ``seed<s>/``, ``.../round<k>/``."""
    base = out if seed == cfg.seed else out / f"seed{seed}"
    return base if k == 1 else base / f"round{k}"


def seed_models(out: Path, cfg: RetrainingConfig) -> list[tuple[int, int, Path]]:
    """(seed, round, controller path) of every retraining ``retrain_seeds`` wrote into ``out``."""
    return [
        (seed, k, round_dir(out, cfg, seed, k) / "model.pt")
        for seed in cfg.seeds()
        for k in range(1, cfg.rounds + 1)
    ]


def _train_nrt(item: tuple[str, Any, str]) -> str:
    """A pool worker's NRT: one torch thread, so two trainings share the two cores (~1.6x one at two threads)."""
    import torch

    from reachability import train

    samples_dir, config, out = item
    torch.set_num_threads(1)
    train(PolicySamples.load(samples_dir), config, out=out, resume=True, progress=False, stale="restart")
    return out


def train_nrts(jobs: list[tuple[Path, Any, Path]], workers: int) -> list[Tube]:
    """NRTs of (samples folder, NRT config, out folder) jobs, on ``workers`` processes (0: here); their tubes."""
    from airsim.infra.executors import make_executor
    from reachability import train

    items = [(str(a), c, str(o)) for a, c, o in jobs]
    pooled = len(items) - len(items) % workers if workers > 1 else 0  # whole waves of the pool
    if pooled:
        make_executor("local", workers=workers).run(_train_nrt, items[:pooled], lambda item, r: None)
    for a, c, o in items[pooled:]:  # the rest here, on every thread (23 s against a lone worker's 29 s)
        train(PolicySamples.load(a), c, out=o, resume=True, stale="restart")
    return [Tube.load(o) for _, _, o in items]


def _nrt_config(cfg: RetrainingConfig, tube: Tube, seed: int) -> Any:
    from reachability.nrt_config import config_of

    return config_of(tube, seed=seed, hidden=cfg.hidden, iterations=cfg.iterations, lr=cfg.lr)


def retrained_samples(
    models: list[Path], samples: PolicySamples, images: Path | None, outs: list[Path], workers: int
) -> list[PolicySamples]:
    """The retrained controllers' samples at the original's states, each saved to ``out/samples``: on the grid
    renders ``images`` (or the samples' kept ones) where given, else rendered again once for all of them."""
    from airsim.datasets import DatasetConfig
    from reachability.policy_blocks import Estimates, read_grid
    from reachability.vision_samples import samples_of_estimates, samples_of_images

    assert samples.grid_shape is not None
    d, kept = samples.domain, images or samples.config.get("images")
    if kept and Path(kept).is_dir() and samples.config.get("images_kept", "all") == "all":
        grid = samples.grid_shape
        news = [samples_of_images(m, kept, grid, d.py_range_m, d.theta_range_deg) for m in models]
    else:
        cfg = DatasetConfig.model_validate(samples.config["render"])
        with tempfile.TemporaryDirectory(prefix="retrained-") as tmp:
            readers = [Estimates(str(m)) for m in models]
            ests, _ = read_grid(cfg, readers, tmp, workers=workers, progress=False, label="retrained")
        news = [samples_of_estimates(m, cfg, e) for m, e in zip(models, ests, strict=True)]
    for new, out in zip(news, outs, strict=True):
        new.save(out / "samples")
    return news


def _retrain_once(
    cfg: RetrainingConfig, parent: Path, parent_tube: Path, seed: int, where: Path
) -> tuple[Path, dict[str, Any], float]:
    """One iteration with ``seed`` from ``parent`` and its tube into ``where``: (model, card, seconds)."""
    from safety.retrain import retrain

    t0 = time.perf_counter()
    model, card = retrain(
        parent,
        parent_tube,
        where / "model",
        conditions=cfg.conditions,
        n=cfg.n,
        share=cfg.share,
        seed=seed,
        workers=cfg.workers,
        epochs=cfg.epochs,
        fine_tune=not cfg.from_scratch,
        overwrite=True,
    )
    return model, card, time.perf_counter() - t0


def retrain_seeds(
    cfg: RetrainingConfig, controller: Path, tube_dir: Path, samples_dir: Path, images: Path | None, out: Path
) -> tuple[list[Retrained], dict[int, Tube], float]:
    """Every seed's ``cfg.rounds`` retrainings (round k mines round k-1's tube) and the baselines over the seeds.

    Round by round: each seed's mining and fine-tuning here, the round's controllers sampled at the
    original's states (one render of them for all), then that round's NRTs (with round 1 the
    baselines' too) two at a time on the pool. Returns the runs (seed order within each round), the
    baselines (seed -> tube) and the seconds the NRTs took. ``images``: the original's grid renders
    where kept (None: the samples' own record says; renders not kept are made again)."""
    tube, samples = Tube.load(tube_dir), PolicySamples.load(samples_dir)
    parents = {s: (controller, tube_dir) for s in cfg.seeds()}
    runs: list[Retrained] = []
    baselines, nrt_s = {}, 0.0
    for k in range(1, cfg.rounds + 1):
        trained = []
        for s in cfg.seeds():
            where = round_dir(out, cfg, s, k)
            trained.append((s, where, *_retrain_once(cfg, *parents[s], s, where)))
        models, wheres = [t[2] for t in trained], [t[1] for t in trained]
        news = retrained_samples(models, samples, images, wheres, cfg.workers)  # one render for the round
        done = [(*t, new) for t, new in zip(trained, news, strict=True)]
        jobs = [(w / "samples", _nrt_config(cfg, tube, s), w / "nrt") for s, w, *_ in done]
        extra = _baseline_jobs(cfg, tube, samples_dir, out) if k == 1 else {}
        t0 = time.perf_counter()
        tubes = train_nrts([*jobs, *extra.values()], cfg.workers)
        nrt_s += time.perf_counter() - t0
        if k == 1:
            baselines = _baselines(cfg, tube, dict(zip(extra, tubes[len(jobs) :], strict=True)))
        for (s, where, model, card, secs, new), nrt in zip(done, tubes, strict=False):
            runs.append(Retrained(s, k, model, card, new, nrt, where, secs))
            parents[s] = (model, where / "nrt")
    return runs, baselines, nrt_s


def _baseline_jobs(
    cfg: RetrainingConfig, tube: Tube, samples_dir: Path, out: Path
) -> dict[int, tuple[Path, Any, Path]]:
    """seed -> NRT job of the original's baseline (its samples), for the seeds whose NRT config is not ``tube``'s."""
    from reachability.nrt_config import config_of

    own = asdict(config_of(tube))
    jobs = {}
    for seed in cfg.seeds():
        tc = _nrt_config(cfg, tube, seed)
        if asdict(tc) != own:
            jobs[seed] = (samples_dir, tc, out / "baseline" / f"seed{seed}")
    return jobs


def _baselines(cfg: RetrainingConfig, tube: Tube, trained: dict[int, Tube]) -> dict[int, Tube]:
    """seed -> the original's NRT with that seed: trained ones, and ``tube`` itself for its own seed."""
    return {s: trained.get(s, tube) for s in cfg.seeds()}
