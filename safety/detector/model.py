"""The failure detector: ``sigma(I) in [0, 1]`` of camera images, its flag at the conformal threshold, and its files.

On disk: ``NAME.pt`` (the ``state_dict``) and ``NAME.json`` (the card: architecture (``arch``: ``compact``,
the default of cards that do not say, or ``effnet-lite0``) and its arguments, input
size, training data digest, metrics, and the conformal threshold with ``n``, ``k``, ``qhat``
once calibrated). It loads with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from airsim.infra import model_files
from airsim.infra.provenance import code_version
from safety.detector.conformal import Threshold
from safety.detector.network import DetectorNet, architecture, detector_inputs

SCHEMA = "failure-detector/1"
DEFAULT_THRESHOLD = 0.5  # flagging level before calibration ("without CP": qhat = 0.5)


class FailureDetector:
    """``score(images) -> sigma (N,)`` in [0, 1]; ``flag(images) -> sigma >= threshold`` (bool (N,)).

    ``calibration`` is the conformal threshold (``safety.detector.conformal``); before calibration the
    detector flags at ``sigma >= 0.5``.
    """

    needs_images = True

    def __init__(
        self,
        model: DetectorNet | nn.Module,
        card: dict[str, Any] | None = None,
        calibration: Threshold | None = None,
        batch_size: int = 256,
    ) -> None:
        self.model = model.eval()
        self.card = dict(card or {})
        self.calibration = calibration
        self.batch_size = batch_size

    @property
    def threshold(self) -> float:
        """The flagging level on ``sigma``: ``1 - qhat`` once calibrated, else 0.5."""
        return self.calibration.threshold if self.calibration else DEFAULT_THRESHOLD

    @property
    def input_size(self) -> tuple[int, int]:
        """(width, height) the frames are resized to."""
        size: tuple[int, int] = self.model.input_size  # type: ignore[assignment]  # both networks keep one
        return size

    @torch.inference_mode()
    def score_inputs(self, inputs: np.ndarray) -> np.ndarray:
        """``sigma`` (N,) float64 of detector inputs (N, 3, h, w) uint8 (``detector_inputs`` at ``input_size``)."""
        out = np.empty(len(inputs))
        for i in range(0, len(inputs), self.batch_size):
            x = torch.from_numpy(np.ascontiguousarray(inputs[i : i + self.batch_size]))
            out[i : i + self.batch_size] = torch.sigmoid(self.model(x)).double().numpy()
        return out

    def score(self, images: np.ndarray) -> np.ndarray:
        """``sigma`` (N,) in [0, 1] of camera images (N, H, W, 3) uint8: the failure probability."""
        return self.score_inputs(detector_inputs(images, self.input_size))

    def flag(self, images: np.ndarray) -> np.ndarray:
        """Whether each image (N, H, W, 3) is flagged as leading to failure (bool (N,))."""
        return self.score(images) >= self.threshold

    def calibrated(self, calibration: Threshold) -> FailureDetector:
        """The same network with another threshold."""
        return FailureDetector(self.model, self.card, calibration, self.batch_size)

    # -- storage ----------------------------------------------------------------------------
    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write ``NAME.pt`` and ``NAME.json`` at ``path`` (``NAME`` or ``NAME.pt``); returns the ``.pt`` path.

        An existing detector is replaced only with ``overwrite`` (the output rule), and a file that
        is not a saved detector never.
        """
        card = {
            **self.card,
            "schema": SCHEMA,
            "arch": self.model.arch,
            "arch_kwargs": self.model.arch_kwargs,
            "input_size": list(self.input_size),
            "calibration": self.calibration.to_json() if self.calibration else None,
            "threshold": self.threshold,
            "code_version": self.card.get("code_version") or code_version(),
        }
        return model_files.write_pair(path, self.model.state_dict(), card, overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> FailureDetector:
        """Read a detector written by ``save`` (weights with ``weights_only=True``)."""
        card, state = model_files.read_pair(path, SCHEMA, "failure detector")
        pt, _ = model_files.pair_paths(path)
        model = model_files.build(architecture(card.get("arch", "compact")), card.get("arch_kwargs", {}), pt)
        model_files.load_state(model, state, pt)
        cal = card.get("calibration")
        calibration = Threshold(alpha=cal["alpha"], n=cal["n"], k=cal["k"], qhat=cal["qhat"]) if cal else None
        extra = {
            k: v
            for k, v in card.items()
            if k
            not in {
                "schema",
                "arch",
                "arch_kwargs",
                "input_size",
                "calibration",
                "threshold",
                "weights",
                "weights_sha256",
            }
        }
        return cls(model, extra, calibration)
