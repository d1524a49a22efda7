"""The limits of a closed-loop run, checked before anything runs: its horizon, and the memory its record takes.

``rollout.run`` keeps every aircraft's every sample (``Trajectories``: states, controls,
estimates, flags, optionally the camera frames), allocated up front. A horizon of 1e9 s asked
for 74.5 GiB and failed in numpy; a horizon of 1e5 s ran for hours without a word. Both are
refused here in one line naming the limit:

- ``MAX_HORIZON_S`` = 1000 s: the longest runway a spec may describe (5,000 m) taxied at the
  default 5 m/s; every aircraft has passed any runway's far end by then.
- ``record_limit_bytes()``: half this machine's memory, at most 16 GiB, for the record of one run.
"""

from __future__ import annotations

import math
from functools import cache

from airsim.infra.errors import InputError
from airsim.loop import dynamics

MAX_HORIZON_S = 1000.0  # 5,000 m (runway_specs' longest) at dynamics.SPEED_MPS = 5 m/s
MAX_RECORD_GIB = 16.0  # the record of one run never asks for more, whatever the machine
GIB = 2**30
# bytes of one sample of one aircraft: states (3 float64), control, estimates (2), alive
SAMPLE_BYTES = 3 * 8 + 8 + 2 * 8 + 1
SPEED_SAMPLE_BYTES = 8 + 1  # speeds and flags, for policies that set the speed


@cache
def record_limit_bytes() -> int:
    """The most memory one run's record may take: half this machine's memory, at most ``MAX_RECORD_GIB``."""
    import psutil

    return int(min(MAX_RECORD_GIB * GIB, psutil.virtual_memory().total / 2))


def horizon_steps(horizon_s: float, dt: float = dynamics.CONTROL_PERIOD_S) -> int:
    """Control steps in ``horizon_s`` (``ceil(horizon / dt)``), after checking it against ``MAX_HORIZON_S``."""
    if not (horizon_s > 0 and math.isfinite(horizon_s)):
        raise InputError(f"`horizon` must be a finite number of seconds > 0; got {horizon_s}.")
    if horizon_s > MAX_HORIZON_S:
        raise InputError(
            f"`horizon` must be at most {MAX_HORIZON_S:g} s (the longest runway, 5,000 m, at "
            f"{dynamics.SPEED_MPS:g} m/s: every aircraft has passed its far end); got {horizon_s:g}."
        )
    if not dt > 0:
        raise InputError(f"`dt` must be > 0 s; got {dt}.")
    return math.ceil(horizon_s / dt - 1e-9)


def check_record(
    n_aircraft: int, steps: int, frame_size: tuple[int, int] | None = None, records_speed: bool = False
) -> int:
    """Bytes the record of ``n_aircraft`` over ``steps`` takes; more than ``record_limit_bytes()`` is refused."""
    per_sample = SAMPLE_BYTES + (SPEED_SAMPLE_BYTES if records_speed else 0)
    if frame_size is not None:
        per_sample += frame_size[0] * frame_size[1] * 3  # (H, W, 3) uint8
    need = n_aircraft * (steps + 1) * per_sample
    limit = record_limit_bytes()
    if need > limit:
        frames = f", frames {frame_size[0]}x{frame_size[1]}" if frame_size is not None else ""
        raise InputError(
            f"the trajectories of {n_aircraft} aircraft over {steps + 1} samples{frames} must fit in "
            f"{limit / GIB:.1f} GiB (half this machine's memory, at most {MAX_RECORD_GIB:g} GiB); they "
            f"need {need / GIB:.1f} GiB: fewer aircraft, a shorter horizon{' or no frames' if frames else ''}."
        )
    return need
