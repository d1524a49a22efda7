"""What a rendered dataset is: runways x conditions x states at one resolution, cut into units.

Rows are ordered runway-major, then condition, then state; every condition of a runway
renders the same states, or (``StatesSpec.per_condition``) each condition its own, so that
every state is rendered once (exchangeable rows: a conformal calibration set). A ``rows`` file
lists the rows themselves, each with its runway and condition, when only some are wanted
(the detector's calibration failures). A unit is one zarr chunk of consecutive rows (it may span two
conditions): it is rendered, written and recorded as done as a whole.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import pickle
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from airsim.camera.aircraft_lights import AircraftLights
from airsim.camera.config import CameraConfig
from airsim.camera.imaging import SENSOR_VERSION, Imaging
from airsim.infra import defaults
from airsim.infra.errors import InputError, MissingInput
from airsim.infra.provenance import sha256_file
from airsim.world.conditions import PARAMETERS, condition
from airsim.world.runways import RunwaySpec, runway

log = logging.getLogger(__name__)
SCHEMA_VERSION = 1
MAX_STATES = 100_000_000  # states per runway, uniform or grid: more would not fit memory (2.4 GB of states)


class StatesSpec(BaseModel):
    """Where the states come from: uniform over the runway's domain, a regular grid, or a file."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["uniform", "grid", "file", "rows"] = Field(
        "uniform", description="how states are chosen (rows: a file of the rows themselves)"
    )
    n: int = Field(1000, ge=1, le=MAX_STATES, description="states per runway (uniform)")
    grid: tuple[int, int, int] = Field((11, 7, 9), description="grid counts along (px, py, theta)")
    file: str | None = Field(
        None,
        description="path of a .npy (N, 3) or .csv (px,py,theta) file; for rows, a .npy (N, 5) of "
        "runway index, condition index, px, py, theta",
    )
    file_sha256: str | None = Field(None, description="content hash of `file`, filled in by `resolve`")
    py_range_m: tuple[float, float] = Field((100.0, 250.0), description="down-track range of the domain")
    theta_range_deg: tuple[float, float] = Field((-30.0, 30.0), description="heading range of the domain")
    px_extent: Literal["domain", "runway"] = Field(
        "domain", description="cross-track range: the domain |px| <= X, or the runway |px| < B (on it)"
    )
    per_condition: bool = Field(
        False,
        description="uniform only: each condition renders its own n states (every state once), not the same n",
    )

    @field_validator("grid")
    @classmethod
    def _grid_positive(cls, v: tuple[int, int, int]) -> tuple[int, int, int]:
        if min(v) < 1:
            raise InputError(f"`grid` counts must all be >= 1; got {','.join(map(str, v))}")
        if math.prod(v) > MAX_STATES:
            raise InputError(
                f"`grid` must hold at most {MAX_STATES:,} states (NX*NY*NTHETA); "
                f"got {','.join(map(str, v))} = {math.prod(v):,}"
            )
        return v

    @model_validator(mode="after")
    def _file_given(self) -> StatesSpec:
        if self.mode in ("file", "rows") and not self.file:
            raise InputError(f"`states` {self.mode} mode needs a path; got none")
        if self.per_condition and self.mode != "uniform":
            raise InputError(f"`per_condition` states must be drawn uniformly; got mode {self.mode!r}.")
        return self


class DatasetConfig(BaseModel):
    """The full recipe of an image dataset; its digest decides whether a folder holds this dataset."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    runways: tuple[str, ...] = Field(
        (defaults.RUNWAY,), min_length=1, description="runway names or spec paths"
    )
    conditions: tuple[str, ...] = Field(("morning-clear",), min_length=1, description="condition names")
    states: StatesSpec = StatesSpec()
    resolution: tuple[int, int] = Field(defaults.RESOLUTION, description="image (width, height)")
    store_size: tuple[int, int] | None = Field(
        None,
        description="(width, height) the images are area-resized to before they are stored (None: as rendered)",
    )
    seed: int = Field(0, ge=0, description="seed of the state sampling and of the sensor's noise")
    imaging: Imaging = Field(Imaging(), description="the camera's exposure, tone curve and noise")
    lights: AircraftLights = Field(AircraftLights(), description="the aircraft's lamps")
    unit_size: int = Field(64, ge=1, le=4096, description="rows per unit (and per zarr chunk)")

    @field_validator("conditions")
    @classmethod
    def _known_conditions(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        for c in v:
            condition(c)
        if len(set(v)) != len(v):
            raise InputError(f"`conditions` must not repeat; got {','.join(v)}")
        return v

    @field_validator("runways")
    @classmethod
    def _known_runways(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        for r in v:
            runway(r)
        return v

    @field_validator("resolution")
    @classmethod
    def _resolution(cls, v: tuple[int, int]) -> tuple[int, int]:
        CameraConfig(resolution=v)
        return v

    @field_validator("store_size")
    @classmethod
    def _store_size(cls, v: tuple[int, int] | None, info: Any) -> tuple[int, int] | None:
        res = info.data.get("resolution")
        if v is not None and res is not None and not (1 <= v[0] <= res[0] and 1 <= v[1] <= res[1]):
            raise InputError(
                f"`store_size` must be at least 1x1 and at most the resolution {res[0]}x{res[1]}; got {v[0]}x{v[1]}."
            )
        return v

    @model_validator(mode="after")
    def _unit_fits_a_chunk(self) -> DatasetConfig:
        from airsim.datasets.limits import check_chunk

        check_chunk(self.unit_size, *self.stored_size)  # before anything renders: the codec's limit
        return self

    @property
    def stored_size(self) -> tuple[int, int]:
        """(width, height) of the stored images."""
        return self.store_size or self.resolution

    def camera(self) -> CameraConfig:
        """The wing camera these images are taken with."""
        return CameraConfig(resolution=self.resolution, imaging=self.imaging, lights=self.lights)


def load_states_file(path: str | Path) -> np.ndarray:
    """States (N, 3) float64 from a .npy or a .csv (columns px, py, theta; a header line is allowed)."""
    p = Path(path)
    if not p.exists():
        raise MissingInput(f"states file {p} does not exist.")
    if p.suffix == ".npy":
        try:
            arr = np.load(p, allow_pickle=False)
        except (ValueError, OSError, EOFError, pickle.UnpicklingError):
            raise InputError(
                f"states file {p} must be a .npy array of numbers (N, 3); it is not one (objects or other "
                "bytes, which would need pickle: refused, as pickles can run code)."
            ) from None
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biuf":
            raise InputError(
                f"states file {p} must hold numbers (px, py, theta rows); got dtype {getattr(arr, 'dtype', '?')}."
            )
    elif p.suffix in (".csv", ".txt"):
        try:
            with warnings.catch_warnings():  # an empty file: numpy warns, we say it in one line below
                warnings.simplefilter("ignore", UserWarning)
                arr = np.loadtxt(p, delimiter=",", ndmin=2, comments="#", skiprows=_header_rows(p))
        except (ValueError, UnicodeDecodeError) as err:
            raise InputError(f"states file {p} must be px,py,theta rows of numbers: {err}") from None
        if arr.size == 0:
            raise InputError(f"states file {p} holds no states (px,py,theta rows).")
    else:
        raise InputError(f"states file must be .npy or .csv; got {p.name!r}.")
    arr = np.asarray(arr, np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"states file {p} must hold (N, 3) rows of px,py,theta; got shape {arr.shape}.")
    if len(arr) == 0:
        raise InputError(f"states file {p} holds no states.")
    bad = np.argwhere(~np.isfinite(arr).all(axis=1)).ravel()
    if len(bad):
        raise InputError(f"states file {p} must be finite; rows {bad[:5].tolist()} hold NaN or inf.")
    return arr


def load_rows_file(
    path: str | Path, n_runways: int, n_conditions: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rows file (.npy (N, 5): runway index, condition index, px, py, theta): the indices and the states."""
    p = Path(path)
    if not p.is_file():
        raise MissingInput(f"rows file {p} does not exist.")
    try:
        arr = np.load(p, allow_pickle=False)
    except (ValueError, OSError, EOFError, pickle.UnpicklingError):
        raise InputError(f"rows file {p} must be a .npy array of numbers (N, 5); it is not one.") from None
    if arr.ndim != 2 or arr.shape[1] != 5 or len(arr) == 0 or arr.dtype.kind not in "biuf":
        raise InputError(
            f"rows file {p} must hold (N >= 1, 5) numbers (runway index, condition index, px, py, theta); "
            f"got {arr.dtype} {arr.shape}."
        )
    idx = arr[:, :2]
    ok = np.isfinite(arr).all() and (idx == np.round(idx)).all()
    ok = ok and (idx >= 0).all() and (idx[:, 0] < n_runways).all() and (idx[:, 1] < n_conditions).all()
    if not ok:
        raise InputError(
            f"rows file {p} must index runways 0..{n_runways - 1} and conditions 0..{n_conditions - 1} "
            "with whole numbers, and hold finite states."
        )
    return idx[:, 0].astype(np.int64), idx[:, 1].astype(np.int64), arr[:, 2:].astype(np.float64)


def outside_domain(states: np.ndarray, spec: RunwaySpec) -> np.ndarray:
    """Rows of ``states`` far outside what the runway's scene shows: |px| > 2 X, py off the runway, |theta| > 90."""
    x = np.asarray(states, np.float64)
    far = (np.abs(x[:, 0]) > 2 * spec.domain_half_width_m) | (np.abs(x[:, 2]) > 90.0)
    far |= (x[:, 1] < -spec.length_m) | (x[:, 1] > 2 * spec.length_m)
    return np.nonzero(far)[0]


def _header_rows(p: Path) -> int:
    with open(p, errors="replace") as f:
        first = f.readline()
    try:
        [float(x) for x in first.split(",")]
        return 0
    except ValueError:
        return 1


@dataclass(frozen=True)
class Unit:
    """Rows [start, stop) of the dataset: one zarr chunk, rendered, written and recorded as a whole."""

    index: int
    start: int
    stop: int


class Plan:
    """The resolved dataset: specs, states per runway, and the units; everything derived from the config."""

    def __init__(self, config: DatasetConfig) -> None:
        st = config.states
        if st.mode in ("file", "rows") and st.file_sha256 is None:
            st = st.model_copy(update={"file_sha256": sha256_file(Path(str(st.file)))})
            config = config.model_copy(update={"states": st})
        self.config = config
        self.specs: list[RunwaySpec] = [runway(r) for r in config.runways]

    @cached_property
    def states(self) -> list[np.ndarray]:
        """States (n, 3) float32 per runway ((conditions * n, 3), condition-major, when ``per_condition``)."""
        st = self.config.states
        out: list[np.ndarray] = []
        seeds = np.random.SeedSequence(self.config.seed).spawn(len(self.specs))
        for spec, ss in zip(self.specs, seeds, strict=True):
            # "runway": just inside the edges (also after the float32 cast): no start is already a failure
            X = spec.domain_half_width_m if st.px_extent == "domain" else spec.half_width_m * (1 - 1e-6)
            lo = np.array([-X, st.py_range_m[0], st.theta_range_deg[0]])
            hi = np.array([X, st.py_range_m[1], st.theta_range_deg[1]])
            if st.mode == "uniform":
                k = len(self.config.conditions) if st.per_condition else 1
                s = np.random.default_rng(ss).uniform(lo, hi, size=(k * st.n, 3))
            elif st.mode == "rows":
                s = self._table[2][self._table[0] == len(out)]
            elif st.mode == "grid":
                axes = [np.linspace(a, b, k) for a, b, k in zip(lo, hi, st.grid, strict=True)]
                s = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            else:
                s = load_states_file(str(st.file))
            out.append(s.astype(np.float32))
        return out

    @cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A rows file's (runway index, condition index, states (N, 3), index into its runway's states)."""
        rw, cond, states = load_rows_file(
            str(self.config.states.file), len(self.specs), len(self.config.conditions)
        )
        within = np.empty(len(rw), np.int64)
        for r in range(len(self.specs)):
            within[rw == r] = np.arange(int((rw == r).sum()))
        return rw, cond, states, within

    @property
    def n_states(self) -> int:
        """States each condition of a runway renders."""
        k = len(self.config.conditions) if self.config.states.per_condition else 1
        return len(self.states[0]) // k

    @property
    def n_rows(self) -> int:
        if self.config.states.mode == "rows":
            return len(self._table[0])
        return len(self.specs) * len(self.config.conditions) * self.n_states

    @cached_property
    def units(self) -> list[Unit]:
        size = self.config.unit_size
        return [Unit(k, s0, min(s0 + size, self.n_rows)) for k, s0 in enumerate(range(0, self.n_rows, size))]

    def rows(self, start: int, stop: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(runway index, condition index, index into the runway's ``states``) of rows [start, stop)."""
        i = np.arange(start, stop)
        if self.config.states.mode == "rows":
            rw, cond, _, within = self._table
            return rw[i], cond[i], within[i]
        block, state = np.divmod(i, self.n_states)
        rw, cond = np.divmod(block, len(self.config.conditions))
        if self.config.states.per_condition:
            state = state + cond * self.n_states  # each condition its own block of states
        return rw, cond, state

    def row_states(self, rw: np.ndarray, st: np.ndarray) -> np.ndarray:
        """States (rows, 3) float32 of rows given as ``rows`` gives them (runways may hold different numbers)."""
        out = np.empty((len(rw), 3), np.float32)
        for r in np.unique(rw):
            out[rw == r] = self.states[r][st[rw == r]]
        return out

    def warn_outside_domain(self) -> None:
        """Log, once, states of a states file that lie far outside a runway's scene (likely a unit mistake)."""
        if self.config.states.mode not in ("file", "rows"):
            return
        for spec, s in zip(self.specs, self.states, strict=True):
            far = outside_domain(s, spec)
            if len(far):
                log.warning(
                    "%d of %d states lie far outside %s's domain (first: row %d = %s); "
                    "their images show little or no runway",
                    len(far),
                    len(s),
                    spec.name,
                    far[0],
                    s[far[0]].tolist(),
                )

    def condition_table(self) -> dict[str, list[float]]:
        """Condition name -> parameter vector (sun_hour, cloud_cover)."""
        return {c: condition(c).vector().tolist() for c in self.config.conditions}

    def digest(self) -> str:
        """Content hash of everything that determines the rows: config, runway specs, code that paints."""
        return hashlib.sha256(json.dumps(self.identity(), sort_keys=True).encode()).hexdigest()[:20]

    def identity(self) -> dict[str, object]:
        from airsim.world.painter import PAINTER_VERSION

        return {
            "sensor_version": SENSOR_VERSION,
            "schema_version": SCHEMA_VERSION,
            "config": _config_identity(self.config),
            "runway_digests": {s.name: s.digest() for s in self.specs},
            "painter_version": PAINTER_VERSION,
            "condition_parameters": list(PARAMETERS),
        }


def _config_identity(config: DatasetConfig) -> dict[str, Any]:
    """The config as hashed; fields at the value they had before they existed are left out, so older
    datasets keep their digest (and resume)."""
    dump = config.model_dump(mode="json")
    if dump.get("store_size") is None:
        dump.pop("store_size", None)
    if dump["states"].get("px_extent") == "domain":
        dump["states"].pop("px_extent")
    if not dump["states"].get("per_condition"):
        dump["states"].pop("per_condition", None)
    if dump["states"].get("mode") == "rows":  # the rows by their content, wherever the file lies
        dump["states"].pop("file", None)
    return dump
