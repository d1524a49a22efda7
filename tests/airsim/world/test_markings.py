"""Every marking the spec draws is in the painted texture and in the camera, on every runway; lights too."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

import airsim
from airsim.camera.config import CameraConfig, project
from airsim.world import markings, painter, runway_lights
from tests.conftest import SMALL

CAM = CameraConfig(resolution=SMALL)
AHEAD_M = 14.0  # the camera looks at a marking from this far


def _footprint(
    frame: painter.MapFrame, poly: np.ndarray, shape: tuple[int, ...]
) -> tuple[slice, slice, np.ndarray]:
    """The map pixels whose centres a metric polygon covers, in a crop around it."""
    px = frame.to_px(poly)
    c0, r0 = np.maximum(np.floor(px.min(axis=0)).astype(int) - 8, 0)
    c1, r1 = np.minimum(np.ceil(px.max(axis=0)).astype(int) + 9, [shape[1], shape[0]])
    mask = np.zeros((r1 - r0, c1 - c0), np.uint8)
    cv2.fillPoly(mask, [np.round((px - [c0, r0] - 0.5) * 16).astype(np.int32)], 1, shift=4)
    return slice(r0, r1), slice(c0, c1), mask > 0


def _found_in_texture(img: np.ndarray, frame: painter.MapFrame, mark: markings.Mark) -> bool:
    """Most of the mark's footprint is nearer its colour than the ground around is, by more than a third.

    A line thinner than a pixel (covering no pixel centre) needs one pixel of its 1 px dilation;
    a designation (a bounding box of glyphs) needs one pixel of its box.
    """
    rows, cols, inside = _footprint(frame, mark.polygon, img.shape)
    patch = img[rows, cols].astype(np.float32) / 255
    grown = cv2.dilate(inside.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    ring = cv2.dilate(grown.astype(np.uint8), np.ones((13, 13), np.uint8)) > 0
    ring &= ~(cv2.dilate(grown.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
    ground = np.linalg.norm(np.median(patch[ring], axis=0) - mark.colour)
    near = np.linalg.norm(patch - mark.colour, axis=-1) < 0.6 * ground
    if mark.text or not inside.any():
        return bool(near[grown if not inside.any() else inside].any())
    return bool(near[inside].mean() >= 0.5)


@pytest.mark.parametrize("name", airsim.runways())
def test_every_marking_of_the_spec_is_in_the_painted_texture(name: str) -> None:
    spec = airsim.runway(name)
    img, frame = painter.paint_runway(spec), painter.map_frame(spec)
    missing = [
        f"{m.kind}@{m.polygon.mean(axis=0).round(1)}"
        for m in markings.marks(spec)
        if not _found_in_texture(img, frame, m)
    ]
    assert not missing, f"{name}: not painted: {missing[:5]} ({len(missing)} in all)"


def test_katls_lead_on_lines_are_not_painted_over() -> None:
    # the regression of issue 34: the pavement and shoulders were painted after the lead-on line
    spec = airsim.runway("KATL")
    img, frame = painter.paint_runway(spec), painter.map_frame(spec)
    r, g, b = (img.astype(int)[..., k] for k in range(3))
    yellow = (r > 150) & (g > 100) & (b < 90)
    for y0, y1 in ((100, 200), (380, 450)):
        (c0, r1), (c1, r0) = frame.to_px(np.array([[-15.5, y0], [15.5, y1]])).astype(int)
        assert yellow[r0:r1, c0:c1].sum() > 100, (y0, y1)


def _state_looking_at(point: np.ndarray, direction: np.ndarray) -> tuple[float, float, float]:
    """An aircraft state whose wing camera looks along ``direction`` at ``point``, AHEAD_M before it."""
    d = direction / np.linalg.norm(direction)
    theta = math.atan2(-d[0], d[1])  # yaw left positive: heading (-sin, cos)
    c, s = math.cos(theta), math.sin(theta)
    cam_offset = np.array([c * CAM.right_m - s * CAM.forward_m, s * CAM.right_m + c * CAM.forward_m])
    x, y = point - AHEAD_M * d - cam_offset
    return (-float(x), float(y), math.degrees(theta))


def _view(mark: markings.Mark, y_near: float) -> tuple[np.ndarray, np.ndarray]:
    """A point of ``mark`` (nearest down-track to ``y_near``) and the direction of its longer side."""
    poly = mark.polygon
    e = np.diff(np.vstack([poly, poly[:1]]), axis=0)
    long_side = e[np.argmax(np.linalg.norm(e, axis=1))]
    centre = poly.mean(axis=0)
    if mark.text:  # the glyphs' near edge (a letter's foot, or the digits')
        return np.array([centre[0], poly[:, 1].min() + 2.0]), np.array([0.0, 1.0])
    u = long_side / np.linalg.norm(long_side)
    half = np.linalg.norm(long_side) / 2
    t = np.clip((y_near - centre[1]) / u[1], -half + 2, half - 2) if abs(u[1]) > 1e-6 and half > 2 else 0.0
    return centre + t * u, u if u[1] >= 0 else -u


def _image_mask(
    state: tuple[float, float, float], poly: np.ndarray, near: np.ndarray, grow_m: float
) -> np.ndarray:
    """Image pixels that see the ground within ``grow_m`` of ``poly`` (inside it by -grow_m), in 6 m around ``near``."""
    cell, n = 0.05, 120
    origin = near - n * cell / 2
    grid = np.zeros((n, n), np.uint8)
    cv2.fillPoly(grid, [np.round((poly - origin) / cell * 16).astype(np.int32)], 1, shift=4)
    k = np.ones((2 * round(abs(grow_m) / cell) + 1,) * 2, np.uint8)
    grown = cv2.dilate(grid, k) if grow_m > 0 else cv2.erode(grid, k)
    rows, cols = np.nonzero(grown)
    pts = np.column_stack([cols * cell + origin[0], rows * cell + origin[1], np.zeros(len(rows))])
    uv = project(CAM, state, pts)
    uv = uv[np.isfinite(uv).all(axis=1)].astype(int)
    w, h = SMALL
    uv = uv[(uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)]
    mask = np.zeros((h, w), bool)
    mask[uv[:, 1], uv[:, 0]] = True
    return mask


def _representatives(spec: airsim.RunwaySpec) -> dict[str, markings.Mark]:
    """One mark of each kind: the one nearest 300 m down-track."""
    out: dict[str, markings.Mark] = {}
    for m in markings.marks(spec):
        best = out.get(m.kind)
        if best is None or abs(m.polygon[:, 1].mean() - 300) < abs(best.polygon[:, 1].mean() - 300):
            out[m.kind] = m
    return out


@pytest.mark.parametrize("name", airsim.runways())
def test_every_kind_of_marking_shows_in_the_camera_when_in_view(sensors: dict, name: str) -> None:
    spec, s = airsim.runway(name), sensors[name]
    failed = []
    for kind, mark in _representatives(spec).items():
        point, direction = _view(mark, 300.0)
        state = _state_looking_at(point, direction)
        img = s.render(state, "morning-overcast").astype(np.float32)
        on = _image_mask(state, mark.polygon, point, -0.05 if not mark.text else 0.0)
        ring = _image_mask(state, mark.polygon, point, 1.5) & ~_image_mask(state, mark.polygon, point, 0.4)
        if on.sum() < 3 or ring.sum() < 3:
            failed.append(f"{kind}: not in view")
            continue
        # yellow: redder than blue, more than the ground around; white: brighter
        score = img[..., 0] - img[..., 2] if mark.colour[2] < 0.5 else img.mean(axis=-1)
        inside, around = np.percentile(score[on], 95 if mark.text else 75), np.median(score[ring])
        if inside < around + 10:
            failed.append(f"{kind}: {inside:.0f} vs {around:.0f} around at {np.round(state, 1)}")
    assert not failed, f"{name}: {failed}"


BULB_COLOURS = {  # what a bulb of each colour must look like at night, (r, g, b) in 0-255
    "white": lambda r, g, b: min(r, g, b) > 200,
    "yellow": lambda r, g, b: r > 200 and r > b + 80,
    "red": lambda r, g, b: r > 200 and r > g + 80,
    "green": lambda r, g, b: g > 200 and g > r + 80,
    "blue": lambda r, g, b: b > 200 and b > r + 80,
}


@pytest.mark.parametrize("name", ["KATL", "KEWR"])
def test_each_light_shows_its_colour_at_night(sensors: dict, name: str) -> None:
    spec, s = airsim.runway(name), sensors[name]
    failed = []
    for ls in runway_lights.light_sets(spec):
        p = ls.positions[np.argmin(np.abs(ls.positions[:, 1] - 400))]
        state = _state_looking_at(p, np.array([0.0, 1.0]))
        img = s.render(state, "night-clear").astype(int)
        bulb = np.array(
            [[p[0], p[1], 0.41 if ls.elevated else 0.09]]
        )  # the glow's centre (airsim.camera.scene)
        col, row = np.round(project(CAM, state, bulb)[0]).astype(int)
        patch = img[row - 1 : row + 2, col - 1 : col + 2].reshape(-1, 3)
        if not any(BULB_COLOURS[ls.colour_name](*px) for px in patch):
            failed.append(f"{ls.element} {ls.colour_name}: {patch.max(axis=0)}")
    assert not failed, f"{name}: {failed}"
