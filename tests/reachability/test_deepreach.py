"""DeepReach: the NRT agrees with the grid and with rollouts, solves the HJB-VI, mirrors, and resumes exactly."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from reachability import GridBRT, PolicySamples, TrainConfig, Tube, grid_brt, train
from reachability.collocation import FocusPool, sample_points
from reachability.deepreach import residual_metrics
from reachability.hjb import hjb_residual
from reachability.policy_field import PolicyField
from reachability.value_net import Architecture, Normalisation, ValueNet
from tests.reachability.conftest import CONDITIONS, GRID_SHAPE, SMALL, Biased
from tests.reachability.test_grid import _two_policies

# a pool of 16,384 supervised trajectories, not the default 131,072 (~5 s a training on one core)
POOL = 16_384
TINY = dataclasses.replace(
    SMALL,
    hidden=32,
    iterations=60,
    points=1024,
    supervise_points=1024,
    supervise_pool=POOL,
    checkpoint_every=20,
)


@pytest.mark.parametrize("condition", CONDITIONS)
def test_nrt_grid_and_rollouts_agree(
    nrt: Tube, grid: GridBRT, rollouts: dict[str, np.ndarray], condition: str
) -> None:
    scores = nrt.compare(grid, condition)
    assert scores["iou"] >= 0.9, scores
    assert scores["false_safe"] < 0.005, scores
    a = nrt.contains(rollouts["states"], condition)  # the policy ignores the condition
    r = rollouts["failed"]
    assert (a & r).sum() / (a | r).sum() >= 0.9


def test_hjb_residual_is_small_on_fresh_points(nrt: Tube, samples: PolicySamples) -> None:
    field = PolicyField.from_samples(samples)
    trained = residual_metrics(nrt, field, n=8192, seed=123)
    torch.manual_seed(0)
    untrained = ValueNet(nrt.model.arch, nrt.model.norm)
    fresh = residual_metrics(Tube(untrained, nrt.domain, nrt.table), field, n=8192, seed=123)
    assert trained["residual_mean"] < 0.1 < fresh["residual_mean"]  # [m/s]
    assert trained["residual_mean"] < 0.1 * fresh["residual_mean"]
    assert trained["residual_p95"] < 0.3


def test_exact_form_residual_at_a_known_solution() -> None:
    """u = 0 and theta = 0: V = l for all t, so the residual min{grad V . f - D_t V, l - V} is 0."""
    from reachability import sample_state_policy
    from tests.reachability.test_grid import Constant

    s = sample_state_policy(Constant(0.0), "KMWH", ["morning-clear"], grid=(3, 2, 3))
    field = PolicyField.from_samples(s)
    model = ValueNet(Architecture(hidden=8, layers=1), Normalisation.of(s.domain, s.table))
    with torch.no_grad():
        model.out.weight.zero_()
        model.out.bias.zero_()  # NN = 0: V = l(x)
    x, t, c = sample_points(field, 256, 10.0, torch.Generator().manual_seed(0))
    x[:, 2] = 0.0
    r, v = hjb_residual(model, field, torch.from_numpy(s.table.params), x, t, c)
    np.testing.assert_allclose(v.detach().numpy(), 10.0 - x[:, 0].abs().numpy(), atol=1e-5)
    np.testing.assert_allclose(r.detach().numpy(), 0.0, atol=1e-5)


def test_mirrored_policy_gives_a_mirrored_nrt() -> None:
    """One NRT of two conditions: Biased(3) under morning-clear, its mirror image Biased(-3) under night-overcast."""
    pair = _two_policies(Biased(3.0), Biased(-3.0))
    # 400 steps of 2,048 + 2,048 points (7 s, not SMALL's 25 s): mirror IoU 0.96, 0.97 against the grid, 0.67 unmirrored
    tube = train(
        pair, dataclasses.replace(SMALL, iterations=400, points=2048, supervise_points=2048), progress=False
    )
    ref = grid_brt(pair, GRID_SHAPE)
    cells = tube.cell_centres(safe_start=True)  # (M, 3) symmetric in px and theta
    mirror = cells * np.array([-1.0, 1.0, -1.0])
    a = tube.contains(cells, "night-overcast")
    b = tube.contains(mirror, "morning-clear")
    assert (a & b).sum() / (a | b).sum() >= 0.85
    assert tube.compare(ref, "morning-clear")["iou"] >= 0.85
    assert tube.compare(ref, "night-overcast")["iou"] >= 0.85
    # the biased tube is not symmetric itself: the mirror test has teeth
    c = tube.contains(mirror, "night-overcast")
    assert (a & c).sum() / (a | c).sum() < 0.7


@pytest.mark.parametrize(
    "change",
    [{}, {"focus_fraction": 0.5}, {"supervise_points": 256, "supervise_pool": 512}],
    ids=["uniform", "focused", "supervised"],
)
def test_checkpoint_resume_continues_exactly(
    samples: PolicySamples, tmp_path: Path, change: dict[str, float]
) -> None:
    # focused: the pool is refreshed at steps 3, 10, 17, 24, 31, so step 30 stops between refreshes
    cfg = dataclasses.replace(TINY, focus_pool=2048, focus_every=7, **change)  # type: ignore[arg-type]
    straight = train(samples, cfg, out=tmp_path / "straight", progress=False)
    part = train(samples, cfg, out=tmp_path / "split", progress=False, stop_at=30)
    assert part.card["training"]["steps_done"] == 30
    assert not (tmp_path / "split" / "model.pt").exists()  # unfinished: checkpoints only
    ckpts = sorted((tmp_path / "split" / "checkpoints").glob("checkpoint-*.pt"))
    assert [p.name for p in ckpts] == ["checkpoint-0000020.pt", "checkpoint-0000030.pt"]
    first = torch.load(ckpts[-1], weights_only=True)["history"]
    resumed = train(samples, cfg, out=tmp_path / "split", resume=True, progress=False)
    assert resumed.card["training"]["steps_done"] == 60
    last = torch.load(tmp_path / "split" / "checkpoints" / "checkpoint-0000060.pt", weights_only=True)
    history = last["history"].numpy()
    np.testing.assert_array_equal(history[:, 0], np.arange(60))  # step count continues from 30
    np.testing.assert_array_equal(history[:30], first.numpy())
    # the losses step by step, and the weights, equal an uninterrupted run's
    whole = torch.load(tmp_path / "straight" / "checkpoints" / "checkpoint-0000060.pt", weights_only=True)
    np.testing.assert_array_equal(history, whole["history"].numpy())
    for k, v in straight.model.state_dict().items():
        torch.testing.assert_close(resumed.model.state_dict()[k], v, rtol=0, atol=0)
    back = Tube.load(tmp_path / "split")
    x = np.random.default_rng(0).uniform(back.domain.lower, back.domain.upper, (100, 3))
    np.testing.assert_array_equal(back.value(x, CONDITIONS[0]), straight.value(x, CONDITIONS[0]))


def test_focus_pool_draws_points_in_proportion_to_their_residual(samples: PolicySamples) -> None:
    field = PolicyField.from_samples(samples)
    pool = FocusPool(size=4096, every=10, band_m=1e9)  # no band: weights |r|
    model = ValueNet(Architecture(hidden=16, layers=2), Normalisation.of(samples.domain, samples.table))
    params = torch.from_numpy(samples.table.params)
    gen = torch.Generator().manual_seed(0)
    pool.refresh(0, model, field, params, 10.0, gen, torch.device("cpu"))
    assert pool.weights is not None and pool.points is not None
    first = pool.points[0].clone()
    pool.refresh(5, model, field, params, 10.0, gen, torch.device("cpu"))  # too soon: kept
    torch.testing.assert_close(pool.points[0], first)
    # the drawn points' mean |r| is the pool's |r|-weighted mean, above its plain mean
    w = pool.weights.double()
    x2, t2, c2 = pool.draw(20_000, torch.Generator().manual_seed(2))
    drawn = hjb_residual(model, field, params, x2, t2, c2)[0].detach().abs().double().mean()
    weighted = (w * w).sum() / w.sum()
    assert abs(float(drawn) - float(weighted)) < 0.05 * float(weighted)
    assert float(weighted) > 1.2 * float(w.mean())
    # with a band, the drawn points lie nearer the zero level set than the pool's
    near = FocusPool(size=4096, every=10, band_m=0.5)
    near.refresh(0, model, field, params, 10.0, gen, torch.device("cpu"))
    x3, t3, c3 = near.draw(4000, gen)
    assert near.points is not None
    v_pool = hjb_residual(model, field, params, *near.points)[1].detach().abs().median()
    v_drawn = hjb_residual(model, field, params, x3, t3, c3)[1].detach().abs().median()
    assert float(v_drawn) < 0.5 * float(v_pool)
    # a pool with zero residual everywhere is drawn uniformly
    pool.weights = torch.zeros_like(pool.weights)
    _, _, c = pool.draw(8000, gen)
    assert abs(float((c == 0).double().mean()) - float((pool.points[2] == 0).double().mean())) < 0.03


def test_resume_refuses_another_config(samples: PolicySamples, tmp_path: Path) -> None:
    train(samples, TINY, out=tmp_path, progress=False, stop_at=20)
    with pytest.raises(ValueError, match=r"`config.lr` must equal the checkpoint's to resume"):
        train(samples, dataclasses.replace(TINY, lr=1e-4), out=tmp_path, resume=True, progress=False)
    longer = train(
        samples, dataclasses.replace(TINY, iterations=80), out=tmp_path, resume=True, progress=False
    )
    assert longer.card["training"]["steps_done"] == 80


def test_vanilla_form_learns_the_initial_condition(samples: PolicySamples) -> None:
    cfg = dataclasses.replace(TINY, form="vanilla", iterations=150, pretrain_fraction=0.5)
    tube = train(samples, cfg, progress=False)
    x = np.random.default_rng(0).uniform(tube.domain.lower, tube.domain.upper, (2000, 3))
    err = np.abs(tube.value(x, CONDITIONS[0], time_s=0.0) - (10.0 - np.abs(x[:, 0])))
    assert err.mean() < 0.5  # [m], from ~6 m untrained


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"form": "exactish"}, "`form` must be one of exact, vanilla; got 'exactish'"),
        ({"iterations": 0}, "`iterations` must be >= 1; got 0"),
        ({"curriculum_fraction": 1.5}, r"`curriculum_fraction` must be in \[0, 1\]; got 1.5"),
        ({"device": "tpu"}, "`device` must be 'cpu' or 'cuda"),
        ({"supervise_points": -1}, "`supervise_points` and `supervise_weight` must be >= 0; got -1"),
    ],
)
def test_bad_config(change: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        TrainConfig(**change)  # type: ignore[arg-type]


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is present")
def test_cuda_without_a_device_is_an_error(samples: PolicySamples) -> None:
    with pytest.raises(ValueError, match="no CUDA device is available"):
        train(samples, dataclasses.replace(TINY, device="cuda"), progress=False)


def test_curriculum_schedule() -> None:
    cfg = TrainConfig(iterations=100, pretrain_fraction=0.1, curriculum_fraction=0.5)
    assert [cfg.t_max(k, 10.0) for k in (0, 9)] == [0.0, 0.0]
    assert cfg.t_max(10, 10.0) == pytest.approx(10.0 / 45)
    assert cfg.t_max(54, 10.0) == 10.0 and cfg.t_max(99, 10.0) == 10.0
    assert cfg.lr_at(0) == cfg.lr and cfg.lr_at(99) == pytest.approx(cfg.lr * cfg.lr_final_fraction)


def test_resuming_from_a_checkpoint_of_other_samples_is_an_error_or_a_fresh_start(
    samples: PolicySamples, tmp_path: Path
) -> None:
    """A checkpoint only resumes the run of the same policy samples; a changed policy never reuses it."""
    cfg = TrainConfig(
        hidden=16, layers=2, iterations=20, points=256, supervise_pool=POOL, checkpoint_every=10
    )
    train(samples, cfg, out=tmp_path, progress=False)
    other = PolicySamples(**{**samples.__dict__, "u": -samples.u})
    with pytest.raises(ValueError, match="was trained on other policy samples"):
        train(other, cfg, out=tmp_path, resume=True, progress=False)
    fresh = train(other, cfg, out=tmp_path, resume=True, stale="restart", progress=False)
    again = train(other, cfg, progress=False)  # the same run without any checkpoint
    x = np.array([[3.0, 120.0, 10.0], [-5.0, 200.0, -20.0]])
    np.testing.assert_allclose(
        fresh.value(x, samples.condition_names[0]), again.value(x, samples.condition_names[0])
    )


def test_a_checkpoint_of_an_older_version_restarts_a_stage_rather_than_failing_it(
    samples: PolicySamples, tmp_path: Path
) -> None:
    """A stage reruns when the code changed; a checkpoint whose config lacks a newer field must not stop it."""
    cfg = TrainConfig(
        hidden=16, layers=2, iterations=20, points=256, supervise_pool=POOL, checkpoint_every=10
    )
    train(samples, cfg, out=tmp_path, progress=False, stop_at=10)
    ckpt = tmp_path / "checkpoints" / "checkpoint-0000010.pt"
    state = torch.load(ckpt, weights_only=True)
    del state["config"]["beyond_theta_deg"]  # as written before the field existed
    torch.save(state, ckpt)
    with pytest.raises(ValueError, match=r"`config.beyond_theta_deg` must equal the checkpoint's"):
        train(samples, cfg, out=tmp_path, resume=True, progress=False)
    fresh = train(samples, cfg, out=tmp_path, resume=True, stale="restart", progress=False)
    again = train(samples, cfg, progress=False)
    x = np.array([[3.0, 120.0, 10.0], [-5.0, 200.0, -20.0]])
    name = samples.condition_names[0]
    np.testing.assert_allclose(fresh.value(x, name), again.value(x, name))
