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


def test_the_texture_cache_keys_on_what_is_left_out() -> None:
    spec = airsim.runway("PAEI")
    full = painter.paint_runway(spec)
    bare = painter.paint_runway(spec, without=frozenset({"centreline_paint"}))
    assert not np.array_equal(full, bare)
    assert np.array_equal(painter.paint_runway(spec), full)  # the cached full map is not the bare one
    cached = sorted(p.name for p in (airsim.infra.paths.cache_dir() / "textures").glob("PAEI-*.npy"))
    assert len(cached) == 2 and any("-no-centreline_paint" in n for n in cached)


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
