"""Attribution by counterfactual renders: which scene element, removed, saves a failing start.

For each start whose vision closed loop fails, the loop is run again from the same start
with one scene element removed at a time (``airsim.camera.elements``: a flag of the scene
built from the runway spec, or of the camera, never a new asset). An element *explains* the
failure when the loop without it stays on the runway for the whole horizon. Several elements
may each save one start: the failure is then counted once for each of them, so an element's
share is the fraction of the failures its removal saves, and the shares may sum past 100%;
*unexplained* is the fraction no single removal saves. Those are run again with groups removed
together (``GROUPS``: everything painted, every light, the shadow and the sky, everything), to
tell a marking's mistake from the light's; a group's share is reported apart, never as a single
element's.

The renders are deterministic (the sensor's noise is seeded by the state), so the default
loop from a start fails again exactly where it failed before, and the only change in a
counterfactual run is the element. The gallery frame of an explained failure is the first
control step where the estimate's cross-track error passes ``error_m``, rendered with and
without the element: the culprit is the region whose pixels change between the two.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from airsim.camera.elements import ELEMENTS, LIT, PAINTED, elements
from airsim.camera.sensor import Sensor, as_states
from airsim.infra import defaults
from airsim.infra.errors import InputError
from airsim.loop import rollout
from airsim.world.runways import RunwaySpec, runway

ERROR_M = 2.0  # the gallery's frame: where the estimate's cross-track error first passes this [m]
CHANGED_LEVELS = 2  # a pixel is the culprit's when a channel changes by more than this (8-bit levels;
# both renders draw the same seeded noise, so an unchanged pixel changes by nothing)
OUTLINE_RGB = (255, 0, 255)  # the culprit's outline in gallery frames
GROUPS: dict[str, tuple[str, ...]] = {  # removed together, for the failures no single removal saves
    "all_markings": PAINTED,
    "all_lights": LIT,
    "shadow_and_sky": ("shadow", "sky"),
    "everything": ELEMENTS,
}


@dataclass(frozen=True)
class StartExplanation:
    """One start: whether its default loop failed, and whether each loop without one element did."""

    start: tuple[float, float, float]  # (px [m], py [m], theta [deg])
    failed: bool  # the default closed loop left the runway within the horizon
    failed_without: dict[str, bool]  # element -> the loop without it left the runway
    error_step: int | None  # first control step where |CTE estimate - px| > error_m (None: never)
    error_state: tuple[float, float, float] | None = None  # the true state at error_step
    error_estimate: tuple[float, float] | None = None  # the network's (CTE [m], HE [deg]) there
    failed_without_group: dict[str, bool] = field(default_factory=dict)  # group -> failed (unexplained only)

    @property
    def saved_by(self) -> tuple[str, ...]:
        """The elements whose removal alone keeps the failing start on the runway."""
        if not self.failed:
            return ()
        return tuple(e for e, f in self.failed_without.items() if not f)

    @property
    def saved_by_group(self) -> tuple[str, ...]:
        """The groups whose removal together keeps a failure no single removal saves on the runway."""
        if not self.failed or self.saved_by:
            return ()
        return tuple(g for g, f in self.failed_without_group.items() if not f)


@dataclass(frozen=True)
class CulpritFrame:
    """The gallery frame of one explained failure and one element that explains it."""

    start_index: int
    element: str
    step: int  # control step of the frame
    state: tuple[float, float, float]
    image: np.ndarray  # (H, W, 3) uint8, the default render
    without: np.ndarray  # (H, W, 3) uint8, the render without the element
    mask: np.ndarray  # (H, W) bool, the pixels that change

    def outlined(self) -> np.ndarray:
        """The default render with the culprit's region outlined (H, W, 3) uint8."""
        return outline(self.image, self.mask)


@dataclass
class Attribution:
    """The explanations of a set of failing starts of one controller on one runway under one condition."""

    runway: str
    condition: str
    elements: tuple[str, ...]
    starts: list[StartExplanation]
    horizon_s: float
    resolution: tuple[int, int]
    error_m: float = ERROR_M
    frames: list[CulpritFrame] = field(default_factory=list)

    @property
    def failures(self) -> list[StartExplanation]:
        """The starts whose default loop failed again (the denominators of the shares)."""
        return [s for s in self.starts if s.failed]

    def counts(self) -> dict[str, int]:
        """Element -> failures its removal saves, then ``unexplained`` -> failures none saves."""
        fails = self.failures
        out = {e: sum(e in s.saved_by for s in fails) for e in self.elements}
        out["unexplained"] = sum(not s.saved_by for s in fails)
        return out

    def shares(self) -> dict[str, float]:
        """``counts`` over the failures (NaN when none failed)."""
        n = len(self.failures)
        return {k: (v / n if n else float("nan")) for k, v in self.counts().items()}

    def group_counts(self) -> dict[str, int]:
        """Group -> failures no single removal saves that removing the group saves; ``unexplained`` -> none does."""
        rest = [s for s in self.failures if not s.saved_by]
        groups = sorted({g for s in rest for g in s.failed_without_group})
        out = {g: sum(g in s.saved_by_group for s in rest) for g in groups}
        out["unexplained"] = sum(not s.saved_by_group for s in rest)
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "runway": self.runway,
            "condition": self.condition,
            "elements": list(self.elements),
            "horizon_s": self.horizon_s,
            "resolution": list(self.resolution),
            "error_m": self.error_m,
            "n_starts": len(self.starts),
            "n_failed": len(self.failures),
            "counts": self.counts(),
            "group_counts": self.group_counts(),
            "starts": [
                {
                    "start": list(s.start),
                    "failed": s.failed,
                    "failed_without": s.failed_without,
                    "saved_by": list(s.saved_by),
                    "failed_without_group": s.failed_without_group,
                    "saved_by_group": list(s.saved_by_group),
                    "error_step": s.error_step,
                    "error_state": s.error_state,
                    "error_estimate": s.error_estimate,
                }
                for s in self.starts
            ],
        }


def changed(a: np.ndarray, b: np.ndarray, levels: int = CHANGED_LEVELS) -> np.ndarray:
    """Pixels (H, W) bool where two renders (H, W, 3) differ by more than ``levels`` in a channel."""
    return np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=2) > levels  # type: ignore[no-any-return]


def outline(image: np.ndarray, mask: np.ndarray, rgb: tuple[int, int, int] = OUTLINE_RGB) -> np.ndarray:
    """A copy of ``image`` (H, W, 3) with the borders of the regions of ``mask`` (H, W) drawn in ``rgb``."""
    out = np.ascontiguousarray(image.copy())
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8))  # join specks into regions
    contours, _ = cv2.findContours(grown, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, rgb, 1)
    return out


def error_step(tr: rollout.Trajectories, i: int, error_m: float) -> int | None:
    """First control step of aircraft ``i`` where |CTE estimate - px| > ``error_m`` [m]; None if never."""
    err = np.abs(tr.estimates[i, :, 0] - tr.states[i, :, 0])  # (T,), NaN where not asked
    over = np.flatnonzero(np.nan_to_num(err, nan=0.0) > error_m)
    return int(over[0]) if len(over) else None


def _at_error(tr: rollout.Trajectories, i: int, step: int | None) -> dict[str, Any]:
    """``error_state`` and ``error_estimate`` of aircraft ``i`` at its error step (empty when there is none)."""
    if step is None:
        return {}
    x, est = tr.states[i, step], tr.estimates[i, step]
    return {
        "error_state": (float(x[0]), float(x[1]), float(x[2])),
        "error_estimate": (float(est[0]), float(est[1])),
    }


def _camera_absent(sensor: Sensor, element: str) -> bool:
    """A camera element the condition does not draw (the lamp off, no shadow): removing it changes no image."""
    if element == "taxi_light":
        return sensor.lamp_levels.get("taxi", 0.0) <= 0.0
    if element == "shadow":
        return not sensor._shadows_on  # noqa: SLF001 (the sensor's own record of the condition)
    return False


def explain(
    policy: Any,
    runway_name: str | RunwaySpec,
    condition: str,
    starts: Iterable[Iterable[float]] | np.ndarray,
    *,
    remove: Sequence[str] = ELEMENTS,
    horizon_s: float = 10.0,
    resolution: tuple[int, int] = defaults.RESOLUTION,
    error_m: float = ERROR_M,
    gallery: bool = True,
    groups: Mapping[str, Sequence[str]] = GROUPS,
) -> Attribution:
    """Rerun ``policy``'s closed loop from each start with each element of ``remove`` left out, one at a time.

    ``policy`` is a vision controller (``airsim.taxinet.load``) or any rollout policy that looks
    at images. The default loop is run first; only its failing starts are rerun. With
    ``gallery`` each explained failure gets a ``CulpritFrame`` per element that saves it. The
    failures no single removal saves are rerun once per group of ``groups`` (``{}``: none).
    """
    for members in groups.values():
        elements(members)  # one line naming an unknown element, before any work
    spec = runway_name if isinstance(runway_name, RunwaySpec) else runway(runway_name)
    names = tuple(e for e in ELEMENTS if e in elements(remove))  # validated, in the registry's order
    if not names:
        raise InputError(f"`remove` must name at least one scene element: {', '.join(ELEMENTS)}.")
    if error_m <= 0:
        raise InputError(f"`error_m` must be > 0 [m]; got {error_m:g}.")
    x0 = as_states(starts)
    with Sensor(spec, resolution=resolution) as base:
        tr = rollout.run(policy, spec, condition, x0, horizon=horizon_s, sensor=base)
        fails = np.flatnonzero(tr.failed)
        steps = {int(i): error_step(tr, int(i), error_m) for i in fails}
        failed_without: dict[int, dict[str, bool]] = {int(i): {} for i in range(len(x0))}
        frames: list[CulpritFrame] = []
        for e in names:
            if not len(fails):
                break
            base.set_condition(condition)
            if _camera_absent(base, e):
                for i in fails:
                    failed_without[int(i)][e] = True
                continue
            with Sensor(spec, resolution=resolution, without={e}) as variant:
                variant.share_exposure(base)
                cf = rollout.run(policy, spec, condition, x0[fails], horizon=horizon_s, sensor=variant)
                for j, i in enumerate(fails):
                    failed_without[int(i)][e] = bool(cf.failed[j])
                    if gallery and not cf.failed[j]:
                        frames.append(_frame(base, variant, tr, int(i), e, steps[int(i)], condition))
        rest = [int(i) for i in fails if all(failed_without[int(i)].values())]
        by_group = _group_runs(policy, base, spec, condition, x0, rest, groups, horizon_s, resolution)
    explained = [
        StartExplanation(
            start=(float(x[0]), float(x[1]), float(x[2])),
            failed=bool(tr.failed[i]),
            failed_without=failed_without[i],
            error_step=steps.get(i),
            **_at_error(tr, i, steps.get(i)),
            failed_without_group=by_group.get(i, {}),
        )
        for i, x in enumerate(x0)
    ]
    return Attribution(
        runway=spec.name,
        condition=condition,
        elements=names,
        starts=explained,
        horizon_s=horizon_s,
        resolution=tuple(resolution),  # type: ignore[arg-type]
        error_m=error_m,
        frames=frames,
    )


def _group_runs(
    policy: Any,
    base: Sensor,
    spec: RunwaySpec,
    condition: str,
    x0: np.ndarray,
    rows: list[int],
    groups: Mapping[str, Sequence[str]],
    horizon_s: float,
    resolution: tuple[int, int],
) -> dict[int, dict[str, bool]]:
    """Row -> group -> whether the loop without the whole group still fails, for ``rows`` of ``x0``."""
    out: dict[int, dict[str, bool]] = {i: {} for i in rows}
    if not rows:
        return out
    for g, members in groups.items():
        base.set_condition(condition)
        with Sensor(spec, resolution=resolution, without=set(members)) as variant:
            variant.share_exposure(base)
            cf = rollout.run(policy, spec, condition, x0[rows], horizon=horizon_s, sensor=variant)
        for j, i in enumerate(rows):
            out[i][g] = bool(cf.failed[j])
    return out


def _frame(
    base: Sensor,
    variant: Sensor,
    tr: rollout.Trajectories,
    i: int,
    element: str,
    step: int | None,
    condition: str,
) -> CulpritFrame:
    """The default and the counterfactual render at the failure's gallery step (the last one if the error never passed)."""
    k = step if step is not None else int(tr.last_index[i])
    x = tr.states[i, k]
    img = base.render(x, condition)
    without = variant.render(x, condition)
    return CulpritFrame(
        start_index=i,
        element=element,
        step=k,
        state=(float(x[0]), float(x[1]), float(x[2])),
        image=img,
        without=without,
        mask=changed(img, without),
    )
