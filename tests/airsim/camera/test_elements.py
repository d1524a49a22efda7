"""Element flags for counterfactual renders: painted elements leave the texture, lit ones the model."""

from __future__ import annotations

import numpy as np
import pytest

import airsim
from airsim.camera import elements as scene_elements
from airsim.camera import scene
from airsim.infra.errors import InputError
from airsim.world import markings, painter, runway_lights
from tests.airsim.world.test_markings import _found_in_texture


def test_a_painted_element_left_out_is_gone_from_the_texture_and_the_rest_stays() -> None:
    spec = airsim.runway("KATL")
    frame = painter.map_frame(spec)
    img = painter.paint_runway(spec, without=frozenset({"side_stripes", "taxiway_lines"}))
    for m in markings.marks(spec):
        gone = m.element in {"side_stripes", "taxiway_lines"}
        assert _found_in_texture(img, frame, m) != gone, (m.kind, m.polygon.mean(axis=0))


def test_the_touchdown_bars_are_an_element_and_only_the_marks_behind_every_start_always_stay() -> None:
    spec = airsim.runway("KMWH")
    by_kind = {m.kind: m.element for m in markings.marks(spec)}
    assert by_kind["touchdown_zone"] == by_kind["aiming_point"] == "touchdown_bars"
    always = {m.kind for m in markings.marks(spec) if m.element is None}
    assert always == {"threshold", "designation"}  # py < 60 m: behind the studies' starts (py >= 100 m)
    assert all(m.polygon[:, 1].max() < 100.0 for m in markings.marks(spec) if m.element is None)
    frame = painter.map_frame(spec)
    img = painter.paint_runway(spec, without=frozenset({"touchdown_bars"}))
    for m in markings.marks(spec):
        assert _found_in_texture(img, frame, m) != (m.element == "touchdown_bars"), (
            m.kind,
            m.polygon.mean(axis=0),
        )


def test_the_texture_cache_keys_on_what_is_left_out() -> None:
    spec = airsim.runway("PAEI")
    full = painter.paint_runway(spec)
    bare = painter.paint_runway(spec, without=frozenset({"centreline_paint"}))
    assert not np.array_equal(full, bare)
    assert np.array_equal(painter.paint_runway(spec), full)  # the cached full map is not the bare one
    cached = sorted(p.name for p in (airsim.infra.paths.cache_dir() / "textures").glob("PAEI-*.npy"))
    assert len(cached) == 2 and any("-no-centreline_paint" in n for n in cached)


def test_without_the_shoulders_only_their_strips_change_and_become_the_ground() -> None:
    spec = airsim.runway("PAEI")  # 6 m shoulders, no taxiway over them
    frame = painter.map_frame(spec)
    full = painter.paint_runway(spec).astype(np.int16)
    bare = painter.paint_runway(spec, without=frozenset({"shoulders"})).astype(np.int16)
    B, sh = spec.half_width_m, spec.surroundings.shoulder_m

    def band(x0: float, x1: float) -> tuple[slice, slice]:
        (c0, r0), (c1, r1) = frame.to_px(np.array([[x0, spec.length_m - 100.0], [x1, 100.0]]))
        return slice(round(r0), round(r1)), slice(round(c0), round(c1))

    runway_, shoulder, beyond = band(-B + 1, B - 1), band(B + 1, B + sh - 1), band(B + sh + 1, B + sh + 20)
    assert np.array_equal(full[runway_], bare[runway_]) and np.array_equal(full[beyond], bare[beyond])
    assert np.abs(full[shoulder] - bare[shoulder]).mean() > 20  # the asphalt strip is gone ...
    assert abs(bare[shoulder].mean() - bare[beyond].mean()) < 5  # ... and reads as the ground beyond it


@pytest.mark.parametrize(
    ("without", "message"),
    [
        ({"grass"}, "unknown scene element 'grass': choose from side_stripes"),
        ({"edge_lights"}, "painted elements"),
    ],
)
def test_the_painter_refuses_an_unknown_or_unpainted_element(without: set[str], message: str) -> None:
    with pytest.raises(InputError, match=message):
        painter.paint_runway(airsim.runway("KMWH"), without=frozenset(without))


def test_lit_elements_left_out_are_gone_from_the_model_and_painted_ones_from_its_texture() -> None:
    spec = airsim.runway("KEWR")
    full = runway_lights.light_sets(spec)
    assert {s.element for s in full} == set(scene_elements.LIT)
    built = scene.build(spec, without=frozenset({"taxiway_lights", "edge_lights", "side_stripes", "sky"}))
    assert set(scene.element_geoms(built.model)) == {"centreline_lights"}
    assert built.without == {"taxiway_lights", "edge_lights", "side_stripes", "sky"}
    with pytest.raises(InputError, match="unknown scene element 'moon'"):
        scene.build(spec, without=frozenset({"moon"}))
