"""TaxiNet: image preprocessing, controller networks, the P-controller policies, training, and storage.

``airsim.taxinet.load(path)`` gives a ``VisionController`` with ``.estimate(images) -> (N, 2)``
and ``.control(images) -> (N,)``.
"""

from airsim.taxinet.controller import (
    MAX_STEER_DEG,
    NoisyStateController,
    TrueStateController,
    VisionController,
    p_control,
    steering_deg,
)
from airsim.taxinet.networks import ARCHITECTURES, TaxiCNN, TaxiNetwork, TinyTaxiNet, build
from airsim.taxinet.preprocess import cnn_features, tiny_features
from airsim.taxinet.storage import load, save
from airsim.taxinet.training import TrainConfig, train

__all__ = [
    "ARCHITECTURES",
    "MAX_STEER_DEG",
    "NoisyStateController",
    "TaxiCNN",
    "TaxiNetwork",
    "TinyTaxiNet",
    "TrainConfig",
    "TrueStateController",
    "VisionController",
    "build",
    "cnn_features",
    "load",
    "p_control",
    "save",
    "steering_deg",
    "tiny_features",
    "train",
]
