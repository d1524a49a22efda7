"""Runway specs: one TOML file per runway under ``assets/runways``, validated, in one registry.

A runway is data: copy a spec file, change it, and the painter and scene builder follow.
Code never branches on a runway's name.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from functools import cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from airsim.infra.errors import InputError
from airsim.infra.paths import RUNWAY_SPECS


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Pavement(_Frozen):
    """Surface of the runway strip."""

    kind: Literal["asphalt", "concrete"] = Field("asphalt", description="base material")
    wear: float = Field(0.3, ge=0, le=1, description="0 = new, 1 = worn: patches, cracks, fading paint")
    rubber: float = Field(0.4, ge=0, le=1, description="tyre rubber deposits around the touchdown zone")
    slabs_m: float = Field(0.0, ge=0, description="concrete slab joint spacing [m]; 0 = no joints")


class Markings(_Frozen):
    """FAA-style runway markings (AC 150/5340-1); lengths in metres."""

    centreline_stripe_m: float = Field(36.5, gt=0, description="centreline stripe length (120 ft)")
    centreline_gap_m: float = Field(24.3, gt=0, description="gap between centreline stripes (80 ft)")
    centreline_width_m: float = Field(0.9, gt=0, description="centreline stripe width (36 in)")
    side_stripes: bool = Field(True, description="continuous side stripes at the pavement edge")
    side_stripe_width_m: float = Field(0.9, gt=0)
    threshold_bars: int = Field(
        8, ge=0, le=16, description="number of threshold bars (split by the centreline)"
    )
    designation: str = Field("", max_length=3, description="runway number and letter, e.g. '32R'")
    touchdown_zone: bool = Field(True, description="touchdown-zone bar groups every 150 m")
    aiming_point: bool = Field(True, description="aiming-point blocks at 300 m")
    paint_fade: float = Field(0.0, ge=0, le=1, description="0 = fresh white paint, 1 = barely visible")


class Lights(_Frozen):
    """Runway and taxiway lights (FAA AC 150/5340-30): fixtures by day, glowing at night; spacings in metres."""

    edge_spacing_m: float = Field(60.0, ge=0, description="runway edge light spacing (<= 200 ft); 0 = none")
    centreline_spacing_m: float = Field(
        15.0, ge=0, description="runway centreline light spacing (50 ft); 0 = none"
    )
    caution_zone_m: float = Field(
        610.0, ge=0, description="yellow edge lights over the last 2,000 ft; 0 = none"
    )
    end_lights: bool = Field(True, description="a row of red runway end lights across the far end")
    taxiway_edge_spacing_m: float = Field(
        60.0, ge=0, description="blue taxiway edge lights (<= 200 ft); 0 = none"
    )
    taxiway_centreline_spacing_m: float = Field(
        30.0, ge=0, description="green taxiway centreline lights on straight lines (100 ft); 0 = none"
    )
    edge_color: tuple[float, float, float] = (1.0, 0.92, 0.7)
    centreline_color: tuple[float, float, float] = (1.0, 1.0, 0.95)


class Taxiway(_Frozen):
    """A paved strip beside or merging into the runway (a taxiway or another runway)."""

    side: Literal["left", "right"]
    kind: Literal["parallel", "merging"] = "merging"
    at_m: float = Field(..., description="down-track position where it meets the runway edge [m]")
    angle_deg: float = Field(30.0, gt=0, le=90, description="angle to the runway for a merging strip")
    offset_m: float = Field(0.0, ge=0, description="gap from the runway edge to a parallel strip [m]")
    width_m: float = Field(15.0, gt=0)
    length_m: float = Field(300.0, gt=0)
    centreline: Literal["yellow", "white", "none"] = "yellow"
    edge_lines: bool = Field(False, description="yellow edge lines on the strip")
    hold_m: float = Field(
        0.0, ge=0, description="runway holding position marking, from the runway centreline [m]; 0 = none"
    )
    lights: bool = Field(
        True, description="blue edge and green centreline lights (with the runway's spacings)"
    )


class Crossing(_Frozen):
    """Another runway crossing this one: its pavement, side stripes and centreline, interrupted on ours."""

    at_m: float = Field(..., ge=0, description="down-track position where its centreline crosses ours [m]")
    angle_deg: float = Field(60.0, ge=15, le=90, description="angle between the two runways")
    width_m: float = Field(30.0, gt=0)


class YellowLine(_Frozen):
    """A painted yellow line on the shoulder or grass beside the runway (e.g. taxiway lead-in lines)."""

    side: Literal["left", "right"]
    offset_m: float = Field(..., ge=0, description="distance outside the runway edge [m]")
    width_m: float = Field(0.3, gt=0)
    double: bool = Field(True, description="two parallel lines (a taxiway edge marking)")
    start_m: float = 0.0
    end_m: float = 2000.0


class Surroundings(_Frozen):
    """What lies around the pavement."""

    shoulder_m: float = Field(3.0, ge=0, description="paved shoulder width outside the edge [m]")
    grass: tuple[float, float, float] = Field(
        (0.33, 0.42, 0.2), description="grass base colour (linear RGB 0-1)"
    )
    grass_variation: float = Field(0.25, ge=0, le=1)
    taxiways: tuple[Taxiway, ...] = ()
    crossings: tuple[Crossing, ...] = ()
    yellow_lines: tuple[YellowLine, ...] = ()


class RunwaySpec(_Frozen):
    """A runway preset: geometry, pavement, markings, lights and surroundings."""

    name: str = Field(..., pattern=r"^[A-Za-z0-9_-]+$")
    description: str = ""
    half_width_m: float = Field(..., gt=0, description="B: the failure set is |px| >= B")
    domain_half_width_m: float = Field(..., gt=0, description="X: the analysis domain is px in [-X, X]")
    length_m: float = Field(1500.0, ge=400, le=5000)
    pavement: Pavement = Pavement()
    markings: Markings = Markings()
    lights: Lights = Lights()
    surroundings: Surroundings = Surroundings()
    seed: int = Field(0, description="seed of the procedural texture noise")

    @model_validator(mode="after")
    def _domain_covers_runway(self) -> RunwaySpec:
        if self.domain_half_width_m < self.half_width_m:
            raise InputError(
                f"`domain_half_width_m` must be >= `half_width_m`; got {self.domain_half_width_m} < {self.half_width_m}"
            )
        return self

    def digest(self) -> str:
        """Content hash of the spec: painted textures are regenerated when it changes."""
        blob = json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


class RunwayError(InputError):
    """An unknown runway name or a malformed runway file."""


def load_spec(path: str | Path) -> RunwaySpec:
    """Read and validate one runway spec file."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise RunwayError(f"runway file {path}: {err}") from None
    try:
        return RunwaySpec.model_validate(raw)
    except ValidationError as err:
        from airsim.infra.errors import one_line

        raise RunwayError(f"runway file {path}: {one_line(err)}") from None


@cache
def _registry() -> dict[str, Path]:
    return {p.stem: p for p in sorted(RUNWAY_SPECS.glob("*.toml"))}


def runways() -> list[str]:
    """Registered runway names."""
    return list(_registry())


def runway(name_or_path: str | Path) -> RunwaySpec:
    """The spec of a registered runway, or of a spec file given by path."""
    key = str(name_or_path)
    if key in _registry():
        return load_spec(_registry()[key])
    if key.endswith(".toml"):
        return load_spec(key)
    raise RunwayError(
        f"unknown runway {key!r}; valid runways: {', '.join(runways())} (or a path to a .toml spec)."
    )
