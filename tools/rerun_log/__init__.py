"""rerun recordings (``.rrd``) of the workbench's results: trajectories, tubes, failure-detector output.

Each ``log_*`` function writes one file with a default viewer layout and returns its path, so
the CLI (``workbench view``) stays thin and tests read real recordings back. rerun itself is
imported on first use, never at import time.
"""

from tools.rerun_log import entities
from tools.rerun_log.detector import log_detector
from tools.rerun_log.surface import surface_from_grid
from tools.rerun_log.trajectories import log_trajectories
from tools.rerun_log.tubes import log_slices, value_image
from tools.rerun_log.viewer import has_display, recording_of, view

__all__ = [
    "entities",
    "has_display",
    "log_detector",
    "log_slices",
    "log_trajectories",
    "recording_of",
    "surface_from_grid",
    "value_image",
    "view",
]
