"""Viewer layouts sent with each recording: what a user sees first when opening the `.rrd`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from tools.rerun_log import entities as E
from tools.rerun_log._recording import DAY_TIMELINE, TIMELINE

if TYPE_CHECKING:
    import rerun.blueprint as rrb

MAX_CAMERA_TABS = 4
"""Camera views in the trajectories layout (failed aircraft first); the others stay one click away."""


def trajectories_view(
    camera_aircraft: Sequence[int],
    look_target: tuple[float, float, float] = (0.0, 175.0, 0.0),
    eye_position: tuple[float, float, float] = (0.0, 60.0, 60.0),
    root: str = "",
    series: Sequence[str] = ("px", "theta", "u"),
    name: str | None = None,
) -> rrb.Container:
    """3D runway view beside the cameras of ``camera_aircraft`` (tabs) and the series, under ``root``."""
    import rerun.blueprint as rrb

    at = f"/{root}/" if root else "/"
    world = rrb.Spatial3DView(
        origin=f"{at}{E.WORLD}",
        name="runway (x = -px, y = py, z up)",
        eye_controls=rrb.EyeControls3D(position=eye_position, look_target=look_target, eye_up=(0, 0, 1)),
    )
    right: list[rrb.Container | rrb.View] = []
    if camera_aircraft:
        cams = [rrb.Spatial2DView(origin=f"{at}{E.camera(n)}", name=f"camera {n}") for n in camera_aircraft]
        right.append(cams[0] if len(cams) == 1 else rrb.Tabs(*cams))
    titles = {
        "px": "cross-track px [m]: true (line), estimate (x)",
        "theta": "heading theta [deg]: true, estimate",
        "u": "control u [rad/s]",
        "flag": "detector flag (1: fallback engaged)",
        "speed": "speed [m/s] (the speed fallback slows down)",
    }
    right += [rrb.TimeSeriesView(origin=f"{at}{E.SERIES}/{q}", name=titles[q]) for q in series]
    right.append(rrb.TextLogView(origin=f"{at}{E.EVENTS}", name="events"))
    shares = ([3.0] if camera_aircraft else []) + [2.0] * len(series) + [1.0]
    return rrb.Horizontal(
        world, rrb.Vertical(*right, row_shares=shares), column_shares=[3, 2], name=name or root or None
    )


def trajectories(
    camera_aircraft: Sequence[int],
    look_target: tuple[float, float, float] = (0.0, 175.0, 0.0),
    eye_position: tuple[float, float, float] = (0.0, 60.0, 60.0),
) -> rrb.Blueprint:
    """3D runway view beside the cameras of ``camera_aircraft`` (tabs) and the px, theta, u series."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        trajectories_view(camera_aircraft, look_target, eye_position),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=True,
    )


def tubes(slice_entities: Sequence[str], surface: bool, day: Sequence[str] = ()) -> rrb.Blueprint:
    """A grid of slice images (one per condition) with the legend, beside the tube surface when logged; with
    ``day`` entities, a row of them over the day and the time panel open on its ``sun_hour`` timeline."""
    import rerun.blueprint as rrb

    slices = [rrb.Spatial2DView(origin=f"/{e}", name=e.rsplit("/", 1)[-1]) for e in slice_entities]
    rows: list[Any] = [rrb.Grid(*slices)]
    if day:
        rows.append(
            rrb.Horizontal(
                *[rrb.Spatial2DView(origin=f"/{e}", name=f"day: {e.rsplit('/', 1)[-1]}") for e in day]
            )
        )
    grid = rrb.Vertical(
        *rows,
        rrb.TextDocumentView(origin=f"/{E.LEGEND}", name="legend"),
        row_shares=[6, 4, 1] if day else [6, 1],
    )
    panels: list[Any] = [rrb.TimePanel(timeline=DAY_TIMELINE)] if day else []
    if not surface:
        return rrb.Blueprint(grid, *panels, collapse_panels=not day)
    mesh = rrb.Spatial3DView(origin=f"/{E.SURFACE}", name="tube surface V = 0 (px, py, theta)")
    return rrb.Blueprint(rrb.Horizontal(grid, mesh, column_shares=[1, 1]), *panels, collapse_panels=not day)


def detector(timeline: str) -> rrb.Blueprint:
    """The scored image beside the FD score (with its threshold) and the flags over ``timeline``."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin=f"/{E.DETECTOR_CAMERA}", name="image (red frame: flagged)"),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin=f"/{E.DETECTOR}/score", name="FD score sigma(I), threshold 1 - qhat"
                ),
                rrb.TimeSeriesView(origin=f"/{E.DETECTOR_FLAG}", name="flag"),
                row_shares=[2, 1],
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=timeline),
        collapse_panels=True,
    )
