"""Failure detection and mitigation: the detector, its conformal threshold, baselines, fallbacks, retraining.

```python
data = safety.build_fd_data(["tubes/KMWH", "tubes/KATL", ...], "runs/fd")     # images labelled by tubes
fd = safety.FailureDetector.load("models/fd")     # .score(images) -> (N,), .flag(images) -> (N,) bool
th = safety.calibrate(failure_scores, alpha=0.005)  # n, k, qhat; refuses when too few failures
pipe = safety.SafetyPipeline(controller, fd, safety.GPSFallback())   # a rollout policy
safety.retrain("models/taxinet", "runs/tube", "models/taxinet-r1")   # mined failures, same recipe
```
"""

from safety.conformal import Threshold, TooFewFailures, calibrate
from safety.detector import FailureDetector, FDNet, FDTrainConfig, train_detector
from safety.ensemble import Ensemble, train_ensemble
from safety.fallback import GPSFallback, SpeedFallback
from safety.fd_data import FDData, FDDataConfig, SplitSpec, build_fd_data
from safety.mining import mine_failure_states
from safety.pipeline import SafetyPipeline, pipeline_samples
from safety.retrain import retrain
from safety.scod import SCOD

__all__ = [
    "SCOD",
    "Ensemble",
    "FDData",
    "FDDataConfig",
    "FDNet",
    "FDTrainConfig",
    "FailureDetector",
    "GPSFallback",
    "SafetyPipeline",
    "SpeedFallback",
    "SplitSpec",
    "Threshold",
    "TooFewFailures",
    "build_fd_data",
    "calibrate",
    "mine_failure_states",
    "pipeline_samples",
    "retrain",
    "train_detector",
    "train_ensemble",
]
