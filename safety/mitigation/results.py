"""What the pipeline's evaluation returns: per-condition tube figures, rollout counts and the control rate.

Volumes are fractions (of the analysis domain, or of the safe starts ``|px| < B``, ``py`` in
[100, 250] m), never percentages: a report scales and rounds them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from safety.mitigation.rate import ControlRate

if TYPE_CHECKING:
    from airsim.loop.rollout import Trajectories
    from reachability import SpeedTube, Tube
    from reachability.verify import ConditionCheck


@dataclass(frozen=True)
class GPSTubeRow:
    """One condition: the VBC's tube against the GPS pipeline's (NRTs at level 0, and calibrated where they were)."""

    condition: str
    vbc_volume: float  # of the domain
    pipeline_volume: float
    vbc_safe_start: float  # of the safe starts
    pipeline_safe_start: float
    fallback_share: float  # grid nodes whose control the fallback replaced
    check: ConditionCheck  # GPS-pipeline rollouts checking its NRT at level 0
    vbc_calibrated_safe_start: float | None = (
        None  # the VBC tube at the tube stage's levels (None: none given)
    )
    level_m: float | None = None  # the GPS tube's calibrated level (None: not calibrated)
    calibrated_safe_start: float | None = None
    calibrated_check: ConditionCheck | None = None  # fresh rollouts checking it


@dataclass(frozen=True)
class UnionRow:
    """One condition: the GPS pipeline's NRT of one frozen noise draw against the union over K draws.

    Volumes on the cells ``UNION_CELLS``; both tubes scored on the same rollouts of the pipeline."""

    condition: str
    vbc_safe_start: float
    nrt_safe_start: float
    union_safe_start: float
    check: ConditionCheck
    union_check: ConditionCheck


@dataclass(frozen=True)
class SpeedRow:
    """One condition: the speed pipeline's tube (speed a 4th state, at its start speed) against the VBC's."""

    condition: str
    vbc_safe_start: float
    nrt_safe_start: float  # the NRT at level 0
    level_m: float  # its checked level (0 where no rollouts chose one)
    at_level_safe_start: float
    reference_safe_start: float  # the exact reference (reachability.SpeedFlowBRT)
    gps_safe_start: float  # the GPS pipeline's NRT, for the comparison
    nrt_volume: float  # of the domain
    at_level_volume: float
    reference_volume: float
    check: ConditionCheck  # speed-pipeline rollouts checking the tube at its level
    reference_check: ConditionCheck  # the reference scored on the same rollouts


@dataclass(frozen=True)
class SpeedTubes:
    """The speed pipeline's rows, how many rollouts chose its levels and how many checked them."""

    rows: list[SpeedRow]
    calibrate_n: int  # tube-safe rollouts per condition choosing the levels (0: the NRT's level 0)
    checks_n: int  # rollouts per condition checking the tube
    train_seconds: float | None

    @property
    def calibrated(self) -> bool:
        """Whether rollouts chose the levels (else the NRT's zero level was checked)."""
        return self.calibrate_n > 0


@dataclass(frozen=True)
class FailureComparison:
    """Closed-loop failures of every policy from the same starts, per condition."""

    starts: np.ndarray  # (n, 3) [m, m, deg]
    failures: dict[str, dict[str, int]]  # policy -> condition -> failed rollouts
    flagged_share: dict[str, dict[str, float]]  # pipeline -> condition -> share of live frames flagged


@dataclass(frozen=True)
class SavedPaths:
    """Paths from starts the pipeline saves (in the VBC's tube, outside the pipeline's), saved to ``folders``."""

    condition: str
    trajectories: dict[str, Trajectories]  # "vbc", "pipeline_gps", "pipeline_speed" (empty: no such start)
    folders: dict[str, Path]


@dataclass
class PipelineEvaluation:
    """Everything the pipeline's evaluation measured, with its tubes (for figures) and its output folder."""

    conditions: list[str]
    out: Path
    samples: int  # the VBC's policy samples
    samples_flagged: int  # of them, flagged by the detector
    threshold: float  # the detector's
    gps_train_seconds: float
    gps: list[GPSTubeRow]
    union_draws: int
    union: list[UnionRow]
    speed: SpeedTubes
    failures: FailureComparison
    paths: SavedPaths
    rate: ControlRate
    tubes: dict[str, Tube | SpeedTube] = field(default_factory=dict)  # "vbc", "gps", "speed"
