"""Environment conditions d: time of day and cloud cover, as continuous parameters with named presets.

A condition is a point ``(sun_hour, cloud_cover)``; the six presets ``<time>-<cloud>`` are
points of that space, so studies can sweep between them. ``lighting(c)`` turns a point
into what the renderer needs (sun direction, colours, ambient, sky, haze, shadow strength).

The sun's azimuth is measured in the runway frame (0 = straight down the runway, 90 = to
the right, 270 = to the left): every runway sees the same sun, and the evening sun comes
from the left and behind, so the aircraft's shadow falls ahead and right, in the camera's view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from airsim.infra.errors import InputError

SUNRISE_H, SUNSET_H = 6.0, 19.0
MAX_ELEVATION_DEG = 55.0


class Condition(BaseModel):
    """A point of the environment space."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sun_hour: float = Field(..., ge=0, lt=24, description="local solar time [h]; night outside 6-19 h")
    cloud_cover: float = Field(..., ge=0, le=1, description="0 = clear sky, 1 = full overcast")
    taxi: Literal["auto", "on", "off"] | None = Field(
        None, description="force the taxi light; None = the camera's setting"
    )
    landing: Literal["auto", "on", "off"] | None = Field(None, description="force the landing light")

    def vector(self) -> np.ndarray:
        """The condition as the parameter vector stored in datasets and fed to tubes: (sun_hour, cloud_cover).

        Lamp switches are not parameters: a tube over conditions assumes the lamps' default rule.
        """
        return np.array([self.sun_hour, self.cloud_cover], np.float32)


PARAMETERS = ("sun_hour", "cloud_cover")
TIMES = {"morning": 8.5, "evening": 18.1, "night": 22.5}
CLOUDS = {"clear": 0.0, "overcast": 0.9}
PRESETS: dict[str, Condition] = {
    f"{t}-{c}": Condition(sun_hour=h, cloud_cover=cc) for t, h in TIMES.items() for c, cc in CLOUDS.items()
}


class ConditionError(InputError):
    """An unknown condition name or a malformed condition."""


def conditions() -> list[str]:
    """Registered condition names ``<time>-<cloud>``."""
    return list(PRESETS)


LAMPS = ("taxi", "landing")


def condition(name_or_value: str | Condition) -> Condition:
    """A preset by name, or ``hour=17.5,cloud=0.3``; either may add lamp switches: ``night-clear,taxi=off``."""
    if isinstance(name_or_value, Condition):
        return name_or_value
    key = name_or_value.strip()
    head, *rest = [t.strip() for t in key.split(",")]
    if head in PRESETS or (head.startswith("hour=") and "=" in head):
        try:
            kv = dict(item.split("=", 1) for item in ([head] if "=" in head else []) + rest)
            base = (
                PRESETS[head].model_dump()
                if head in PRESETS
                else {"sun_hour": float(kv.pop("hour")), "cloud_cover": float(kv.pop("cloud", 0.0))}
            )
            unknown = set(kv) - set(LAMPS)
            if unknown:
                raise ValueError(f"unknown key {sorted(unknown)[0]!r}")
            return Condition(**{**base, **kv})
        except Exception as err:
            raise ConditionError(
                f"condition {key!r} must be a preset or 'hour=H,cloud=C' with 0<=H<24, 0<=C<=1, optionally "
                f"with taxi=/landing= auto, on or off ({_first_line(err)})."
            ) from None
    raise ConditionError(
        f"unknown condition {key!r}; valid conditions: {', '.join(conditions())} (or 'hour=H,cloud=C'; "
        "either may add ',taxi=on|off|auto' or ',landing=on|off|auto')."
    )


def _first_line(err: Exception) -> str:
    text = str(err).strip().splitlines()
    return " ".join(t.strip() for t in text[:3]) if text else type(err).__name__


def name_of(c: Condition) -> str:
    """The preset name of ``c`` (with its lamp switches), or its ``hour=..,cloud=..`` form."""
    switches = "".join(f",{k}={getattr(c, k)}" for k in LAMPS if getattr(c, k) is not None)
    plain = c.model_copy(update={k: None for k in LAMPS})
    for name, p in PRESETS.items():
        if p == plain:
            return name + switches
    return f"hour={c.sun_hour:g},cloud={c.cloud_cover:g}" + switches


def parse_list(spec: str) -> list[str]:
    """``'all'`` or a list of conditions -> validated names.

    Conditions are separated by commas or semicolons; a custom one keeps its parameters
    together, so ``morning-clear,hour=17.2,cloud=0.4`` is two conditions (``cloud=`` belongs
    to the ``hour=`` before it), and ``night-clear,taxi=off`` is one.
    """
    if spec.strip() == "all":
        return conditions()
    names: list[str] = []
    for tok in (t.strip() for t in spec.replace(";", ",").split(",")):
        if not tok:
            continue
        if "=" in tok and not tok.startswith("hour=") and names:
            names[-1] += "," + tok  # a parameter (cloud=, taxi=, landing=) of the condition before it
        else:
            names.append(tok)
    if not names:
        raise ConditionError(
            f"conditions must be 'all' or a comma list of {', '.join(conditions())}; got {spec!r}."
        )
    for n in names:
        condition(n)
    return names


@dataclass(frozen=True)
class Lighting:
    """What the renderer sets for one condition (colours linear RGB in [0, 1])."""

    sun_dir: tuple[float, float, float]  # direction the light travels, world frame
    sun_elevation_deg: float
    sun_diffuse: tuple[float, float, float]
    ambient: tuple[float, float, float]
    sky_top: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    fog_rgb: tuple[float, float, float]
    fog_start_m: float
    fog_end_m: float
    shadow_alpha: float  # 1 - (shadowed / lit) brightness of the ground
    night: float  # 0 = day, 1 = full night: runway lights and taxi light
    specular: float


def _lerp(a: tuple[float, ...], b: tuple[float, ...], t: float) -> tuple[float, float, float]:
    t = min(max(t, 0.0), 1.0)
    return tuple(float(x + (y - x) * t) for x, y in zip(a, b, strict=True))  # type: ignore[return-value]


def sun_position(hour: float) -> tuple[float, float]:
    """(elevation, azimuth) [deg] in the runway frame for a solar time; negative elevation = below the horizon."""
    f = (hour - SUNRISE_H) / (SUNSET_H - SUNRISE_H)
    elevation = (
        MAX_ELEVATION_DEG * math.sin(math.pi * f) if 0 <= f <= 1 else -20.0 * min(abs(f), abs(f - 1), 1) - 1
    )
    azimuth = 100.0 + 150.0 * min(max(f, 0.0), 1.0)  # from behind-right (morning) to behind-left (evening)
    return elevation, azimuth


def lighting(c: Condition) -> Lighting:
    """Light, sky and haze of condition ``c``."""
    elev, az = sun_position(c.sun_hour)
    cloud = c.cloud_cover
    day = min(max((elev + 4.0) / 8.0, 0.0), 1.0)  # civil twilight blend
    low = min(max(1 - elev / 25.0, 0.0), 1.0)  # how much the low sun reddens
    e, a = math.radians(max(elev, 2.0)), math.radians(az)
    # world frame: x right, y down the runway, z up; the light travels from the sun toward the ground
    to_sun = (math.cos(e) * math.sin(a), math.cos(e) * math.cos(a), math.sin(e))
    sun_dir = (-to_sun[0], -to_sun[1], -to_sun[2])
    sun_color = _lerp((1.0, 0.98, 0.94), (1.0, 0.62, 0.36), low)
    # clear sky: ambient from the sky dome plus the sun's direct beam; a low sun leaves a dim ambient
    amb_clear = 0.28 * (1 - 0.45 * low)
    direct_clear = 0.55 + 0.35 * math.sin(e)
    irradiance_clear = amb_clear + direct_clear * math.sin(e)
    # cloud turns the beam into diffuse light and loses about half of it: flatter and darker
    direct = day * (1 - 0.85 * cloud) * direct_clear
    sun_diffuse = tuple(x * direct for x in sun_color)
    amb_day = (1 - cloud) * amb_clear + cloud * 0.5 * irradiance_clear
    amb_tint = _lerp((0.92, 0.96, 1.0), (1.0, 0.85, 0.75), low * (1 - cloud))
    amb = day * amb_day + (1 - day) * 0.06  # night: moonlight and the airport's glow
    ambient = tuple(x * amb for x in amb_tint)
    clear_top = _lerp((0.22, 0.42, 0.78), (0.3, 0.32, 0.55), low)
    clear_hor = _lerp((0.68, 0.78, 0.9), (0.98, 0.62, 0.38), low)
    grey = 0.62 - 0.12 * low
    top = _lerp(clear_top, (grey, grey, grey + 0.02), cloud)
    hor = _lerp(clear_hor, (grey + 0.08, grey + 0.08, grey + 0.09), cloud)
    night_top, night_hor = (0.005, 0.007, 0.02), (0.03, 0.035, 0.06)
    top, hor = _lerp(night_top, top, day), _lerp(night_hor, hor, day)
    # shadowed / lit ratio on flat ground = ambient / (ambient + diffuse * cos(incidence))
    lit = amb + direct * math.sin(e)
    shadow_alpha = 0.0 if lit <= 0 else float(direct * math.sin(e) / lit) * day
    return Lighting(
        sun_dir=sun_dir,
        sun_elevation_deg=elev,
        sun_diffuse=sun_diffuse,  # type: ignore[arg-type]
        ambient=ambient,  # type: ignore[arg-type]
        sky_top=top,
        sky_horizon=hor,
        fog_rgb=hor,
        fog_start_m=150.0 - 110.0 * cloud,
        fog_end_m=2500.0 - 1900.0 * cloud,
        shadow_alpha=min(shadow_alpha, 0.85),
        night=1 - day,
        specular=0.12 * day * (1 - cloud),
    )
