"""The procedural painter: markings where the spec puts them, features by spec, and the cache."""

from __future__ import annotations

import numpy as np

import airsim
from airsim.world import painter


def _pixel(spec: airsim.RunwaySpec, img: np.ndarray, x: float, y: float) -> np.ndarray:
    col, row = painter.map_frame(spec).to_px(np.array([[x, y]]))[0]
    return img[int(row), int(col)].astype(float)


def test_centreline_stripes_are_white_and_gaps_are_pavement() -> None:
    spec = airsim.runway("KMWH")
    img = painter.paint_runway(spec)
    (y0, y1), (y2, _) = painter.centreline_stripes(spec)[:2]
    stripe = _pixel(spec, img, 0.0, (y0 + y1) / 2)
    gap = _pixel(spec, img, 0.0, (y1 + y2) / 2)
    assert stripe.mean() > 200 and stripe.mean() > gap.mean() + 40
    assert abs((y1 - y0) - spec.markings.centreline_stripe_m) < 1e-9
    assert abs((y2 - y1) - spec.markings.centreline_gap_m) < 1e-9


def test_grass_beyond_the_pavement_is_green() -> None:
    spec = airsim.runway("KATL")
    img = painter.paint_runway(spec)
    r, g, b = _pixel(spec, img, -60.0, 700.0)
    assert g > r and g > b


def test_yellow_lines_are_painted_where_the_spec_says() -> None:
    spec = airsim.runway("KSFO")
    line = spec.surroundings.yellow_lines[0]
    img = painter.paint_runway(spec)
    r, g, b = _pixel(spec, img, spec.half_width_m + line.offset_m + line.width_m / 2, 400.0)
    assert r > 180 and g > 130 and b < 90


def test_textures_are_cached_by_spec_digest_and_repainted_when_the_spec_changes() -> None:
    spec = airsim.runway("KEWR")
    first = painter.paint_runway(spec)
    again = painter.paint_runway(spec)
    assert np.array_equal(first, again)
    changed = spec.model_copy(update={"seed": spec.seed + 1})
    assert changed.digest() != spec.digest()
    assert not np.array_equal(painter.paint_runway(changed), first)


def test_painting_is_deterministic() -> None:
    spec = airsim.runway("PAEI")
    assert np.array_equal(
        painter.paint_runway(spec, use_cache=False), painter.paint_runway(spec, use_cache=False)
    )


def test_two_processes_painting_one_runway_on_a_cold_cache_do_not_collide(monkeypatch, tmp_path) -> None:
    # The race of two render workers on a fresh machine: A writes its temporary file, B writes
    # and renames its own, then A renames. With one shared temporary name A's file is gone.
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    spec = airsim.runway("KMWH")
    real_save, real_pid = np.save, painter.os.getpid
    raced = []

    def save_then_let_another_worker_finish(file, arr, *args, **kwargs):  # type: ignore[no-untyped-def]
        real_save(file, arr, *args, **kwargs)
        if not raced:
            raced.append(True)
            monkeypatch.setattr(painter.os, "getpid", lambda: real_pid() + 1)
            painter.paint_runway(spec)
            monkeypatch.setattr(painter.os, "getpid", real_pid)

    monkeypatch.setattr(painter.np, "save", save_then_let_another_worker_finish)
    img = painter.paint_runway(spec)
    cached = sorted(p.name for p in (tmp_path / "textures").iterdir())
    assert len(cached) == 1 and cached[0].endswith(".npy") and not cached[0].startswith(".")
    assert np.array_equal(np.load(tmp_path / "textures" / cached[0]), img)
