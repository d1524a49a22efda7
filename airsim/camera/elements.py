"""The scene elements a counterfactual render can remove, one name each (``workbench explain``).

Each is a flag of the scene built from the runway spec, not a new asset: painted ones are left out of
the ground texture (``airsim.world.painter``; the ``shoulders``, the paved strips beyond the runway's
edges, become the ground around them), lit ones out of the model (``airsim.camera.scene``), and the
rest out of the camera's image (``airsim.camera.sensor``).
"""

from __future__ import annotations

from collections.abc import Iterable

from airsim.infra.errors import InputError

# touchdown_bars: the touchdown-zone and aiming-point bars either side of the centreline (the threshold bars and the
# designation, behind every start the studies take, stay painted)
PAINTED: tuple[str, ...] = (
    "side_stripes",
    "centreline_paint",
    "touchdown_bars",
    "taxiway_lines",
    "shoulders",
)
LIT: tuple[str, ...] = ("centreline_lights", "edge_lights", "taxiway_lights")
CAMERA: tuple[str, ...] = ("shadow", "taxi_light", "sky")
ELEMENTS: tuple[str, ...] = PAINTED + LIT + CAMERA


def elements(names: Iterable[str]) -> frozenset[str]:
    """The set of element names, refusing an unknown one in one line that lists the known ones."""
    chosen = frozenset(names)
    unknown = sorted(chosen - set(ELEMENTS))
    if unknown:
        raise InputError(f"unknown scene element {unknown[0]!r}: choose from {', '.join(ELEMENTS)}")
    return chosen
