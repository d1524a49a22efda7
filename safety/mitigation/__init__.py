"""Mitigation: the safety pipeline (detector + fallback), its fallbacks, and its evaluation against the VBC.

```python
pipe = SafetyPipeline(controller, detector, fallback("gps", seed=0))   # a rollout policy
ev = evaluate_pipeline("models/taxinet", "models/detector", "runs/tube", "runs/policy", "runs/mitigation",
                       PipelineEvalConfig(verify_n=40, calibrate_n=40))   # tubes, rollouts, control rate
ev.speed.rows[0].at_level_safe_start, ev.failures.failures["VBC"], ev.rate["ratio"]
```
"""

from safety.mitigation.config import PipelineEvalConfig
from safety.mitigation.evaluation import POLICIES, evaluate_pipeline
from safety.mitigation.failures import compare_failures, saved_paths, shared_starts
from safety.mitigation.fallback import DECEL_MPS2, FALLBACKS, Fallback, GPSFallback, SpeedFallback, fallback
from safety.mitigation.gps_tube import UNION_CELLS, gps_tube_rows, train_gps_tube, union_rows
from safety.mitigation.pipeline import (
    Detector,
    SafetyPipeline,
    flag_dataset,
    flagged_samples,
    pipeline_samples,
    sample_flags,
    speed_policy,
)
from safety.mitigation.rate import ControlRate, control_rate
from safety.mitigation.render_flags import DetectorScores, policy_flags
from safety.mitigation.results import (
    FailureComparison,
    GPSTubeRow,
    PipelineEvaluation,
    SavedPaths,
    SpeedRow,
    SpeedTubes,
    UnionRow,
)
from safety.mitigation.speed_tube import speed_tubes, train_speed_tubes

__all__ = [
    "DECEL_MPS2",
    "FALLBACKS",
    "POLICIES",
    "UNION_CELLS",
    "ControlRate",
    "Detector",
    "DetectorScores",
    "FailureComparison",
    "Fallback",
    "GPSFallback",
    "GPSTubeRow",
    "PipelineEvalConfig",
    "PipelineEvaluation",
    "SafetyPipeline",
    "SavedPaths",
    "SpeedFallback",
    "SpeedRow",
    "SpeedTubes",
    "UnionRow",
    "compare_failures",
    "control_rate",
    "evaluate_pipeline",
    "fallback",
    "flag_dataset",
    "flagged_samples",
    "gps_tube_rows",
    "pipeline_samples",
    "policy_flags",
    "sample_flags",
    "saved_paths",
    "shared_starts",
    "speed_policy",
    "speed_tubes",
    "train_gps_tube",
    "train_speed_tubes",
    "union_rows",
]
