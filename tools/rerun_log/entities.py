"""Entity paths of the recordings, in one place: loggers, blueprints and tests all use these names."""

from __future__ import annotations

# -- trajectories (log_trajectories) --------------------------------------------------------------
WORLD = "world"  # 3D, right-handed, z up: x = -px (to the right looking down-track), y = py, z up [m]
RUNWAY = "world/runway"  # /pavement (mesh), /centreline, /edges (|px| = B), /domain (|px| = X)
AIRCRAFT = "world/aircraft"  # /<n>/path (line strip), /<n>/pose (arrow on "time"), /<n>/failure
CAMERA = "camera"  # /<n>: the frame aircraft n saw at each control step
SERIES = "series"  # /px, /theta: /<n>/true and /<n>/estimate; /u/<n>
EVENTS = "events"  # text log: failures

# -- tubes (log_slices) ---------------------------------------------------------------------------
SLICES = "tube/slices"  # /<condition>: value map over (px, theta) as an image
SURFACE = "tube/surface"  # mesh of {V = 0} in (px, py, theta) coordinates; /<condition> for several
LEGEND = "tube/legend"  # text: axes and colours of the slices
DAY = "tube/day"  # /<cloud>: a continuous tube's slice at each hour, on the "sun_hour" timeline

# -- failure detector (log_detector) --------------------------------------------------------------
DETECTOR = "detector"
DETECTOR_CAMERA = "detector/camera"  # the image scored at each step; /flag: red frame when flagged
DETECTOR_SCORE = "detector/score/sigma"  # sigma(I) in [0, 1]
DETECTOR_THRESHOLD = "detector/score/threshold"  # 1 - qhat, when given
DETECTOR_FLAG = "detector/flag"  # 1 where sigma >= 1 - qhat


def aircraft(n: int) -> str:
    """Entity of aircraft ``n`` in the 3D world."""
    return f"{AIRCRAFT}/{n}"


def camera(n: int) -> str:
    """Entity of the camera frames of aircraft ``n``."""
    return f"{CAMERA}/{n}"


def series(quantity: str, n: int, kind: str | None = None) -> str:
    """Entity of a scalar series: ``quantity`` in px/theta/u, ``kind`` true/estimate (None for u)."""
    return f"{SERIES}/{quantity}/{n}" + (f"/{kind}" if kind else "")
