"""The failure detector: its data, network, training, conformal threshold, evaluation (Table I) and baselines.

```python
data = detector.build_detector_data(["tubes/KMWH"], "runs/detector/data")   # images labelled by tubes
path, det = detector.train_from_data(data.path, "models/detector")          # DetectorTrainConfig()
path, th = detector.calibrate_from_data(path, data.path, alpha=0.005)        # n, k, qhat; refuses when too few
ev = detector.evaluate_detector(path, data.path, DetectorConfig(), controller="models/taxinet")   # Table I
run = detector.run_workflow(["tubes/KMWH"], "runs/detector", DetectorConfig(), controller="models/taxinet")
```

One module per idea: ``data`` (splits labelled by tube membership), ``tube_labels`` (which tube labels
which row, also a tube over the day at any hour), ``network`` (the CNN and its
input), ``efficientnet_lite`` and ``pretrained`` (the ImageNet EfficientNet-Lite0 detector of the
``[pretrained]`` extra), ``distil`` (a compact student of a teacher's scores), ``model`` (``FailureDetector``: score, flag, files), ``training``, ``fit`` (train and calibrate
on saved data), ``conformal``, ``metrics``, ``table_one`` (the paper's Table I), ``baselines``,
``ensemble``, ``scod``, ``prediction_error``, ``comparison`` (detectors at equal recall),
``label_maps``, ``evaluation`` (the evaluation workflow), ``workflow`` (its config, and data ->
detector -> threshold -> evaluation in one call), and ``history_data``, ``history``, ``history_fit`` (a
detector that also sees the controller's last estimates, on rows that end its closed loop).
"""

from safety.detector.baselines import Baselines, fit_baselines
from safety.detector.config import DetectorConfig
from safety.detector.conformal import DEFAULT_ALPHA, Threshold, TooFewFailures, calibrate
from safety.detector.data import (
    PAPER_SIZES,
    DetectorData,
    DetectorDataConfig,
    Split,
    SplitSpec,
    build_detector_data,
)
from safety.detector.distil import distil
from safety.detector.evaluation import DetectorEvaluation, evaluate_detector
from safety.detector.fit import calibrate_from_data, train_from_data
from safety.detector.model import FailureDetector
from safety.detector.network import INPUT_SIZE, DetectorNet, detector_inputs
from safety.detector.pretrained import PretrainedDetectorNet
from safety.detector.training import DetectorTrainConfig, train_detector
from safety.detector.workflow import DetectorRun, run_workflow

__all__ = [
    "DEFAULT_ALPHA",
    "INPUT_SIZE",
    "PAPER_SIZES",
    "Baselines",
    "DetectorConfig",
    "DetectorData",
    "DetectorDataConfig",
    "DetectorEvaluation",
    "DetectorNet",
    "DetectorRun",
    "DetectorTrainConfig",
    "FailureDetector",
    "PretrainedDetectorNet",
    "Split",
    "SplitSpec",
    "Threshold",
    "TooFewFailures",
    "build_detector_data",
    "calibrate",
    "calibrate_from_data",
    "detector_inputs",
    "distil",
    "evaluate_detector",
    "fit_baselines",
    "run_workflow",
    "train_detector",
    "train_from_data",
]
