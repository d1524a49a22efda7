"""The detector workflow's one config: the data splits, training, calibration, evaluation and baselines.

The study file's ``[detector]`` section, the `workbench detector` commands' defaults and the Python
API (``safety.detector.run_workflow``) all read this model, so each default is written here once
(or, for a part with its own config, in that config: the splits in ``DetectorDataConfig``, the
training in ``DetectorTrainConfig``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from airsim.infra import defaults
from safety.detector.baselines import SCOD_K
from safety.detector.conformal import DEFAULT_ALPHA
from safety.detector.data import DetectorDataConfig, SplitSpec
from safety.detector.training import DetectorTrainConfig

_DATA = DetectorDataConfig()
_TRAIN = DetectorTrainConfig()


class DetectorConfig(BaseModel):
    """Splits (default: the paper's, at CPU size), training, alpha, the evaluation, and which baselines to fit."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    train: SplitSpec = Field(_DATA.train, description="the runways and conditions the detector learns from")
    calib: SplitSpec = Field(
        _DATA.calib, description="fresh states of the same; its on-runway failures calibrate"
    )
    test: SplitSpec = Field(_DATA.test, description="the held-out time of day on every runway")
    states: Literal["runway", "domain"] = Field(
        _DATA.states,
        description="detector states on the runway |px| < B, or over the domain (off-runway frames apart)",
    )
    store_size: tuple[int, int] | None = Field(
        _DATA.store_size,
        description="(width, height) frames are stored at (None: as rendered; the paper's sizes: 180 x 100)",
    )
    alpha: float = Field(DEFAULT_ALPHA, gt=0, lt=1, description="target miss rate: recall >= 1 - alpha")
    online_share: float = Field(
        0.5, gt=0, lt=1, description="share of a test group's failures given to online re-calibration"
    )
    held_out: float = Field(
        _DATA.held_out,
        ge=0,
        lt=1,
        description="share of the calibration states kept out of calibration: their failures test the guarantee",
    )
    confirm_band_m: float = Field(
        _DATA.confirm_band_m,
        ge=0,
        le=1,
        description="rows within this [m] of the tube's boundary are labelled by their own closed loop (0: the NRT's sign)",
    )
    arch: Literal["compact", "effnet-lite0"] = Field(
        _TRAIN.arch,
        description='the detector network: "compact" (from scratch) or "effnet-lite0" (ImageNet EfficientNet-Lite0, '
        "the [pretrained] extra), each at its recipe (DetectorTrainConfig.preset)",
    )
    epochs: int = Field(_TRAIN.epochs, ge=1, description="training epochs of the detector")
    seed: int = Field(
        0, ge=0, description="seed of the splits' states, the training, the online split, galleries"
    )
    ensemble: bool = Field(True, description="fit the 5-controller ensemble baseline")
    ensemble_epochs: int | None = Field(None, ge=1, description="epochs per member (default: the recipe's)")
    scod: bool = Field(True, description="fit the SCOD baseline on the controller's training images")
    scod_k: int = Field(SCOD_K, ge=1, description="rank of SCOD's Fisher sketch")
    label_map: tuple[str, str] | None = Field(
        None, description="(runway, condition) of the label maps at py = SLICE_PY_M (110 m); None: no maps"
    )
    label_map_cells: int = Field(25, ge=2, description="grid cells along px and theta of the label maps")
    workers: int = Field(defaults.WORKERS, ge=0, description="render processes (0: in this process)")

    def data_config(self) -> DetectorDataConfig:
        """The splits and their sampling, as the data builder takes them."""
        return DetectorDataConfig(
            train=self.train,
            calib=self.calib,
            test=self.test,
            states=self.states,
            store_size=self.store_size,
            held_out=self.held_out,
            confirm_band_m=self.confirm_band_m,
            seed=self.seed,
        )

    def train_config(self) -> DetectorTrainConfig:
        """The training settings (the rest at ``DetectorTrainConfig``'s defaults)."""
        return DetectorTrainConfig.preset(self.arch, epochs=self.epochs, seed=self.seed)
