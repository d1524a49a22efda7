"""A failure detector that sees the controller's recent estimates beside the frame.

A single frame cannot tell a misread marking from a true offset; the way there can. A controller
that misreads its offset reports a motion its own yaw rates could not have made: its estimate jumps
where the dynamics say it should drift. ``history_features`` turns the last ``k`` estimates and yaw
rates (``safety.detector.history_data``) into that evidence: the current estimate, the past ones
relative to it, the yaw rates, and the one-step residuals between each estimate's change and the
change the dynamics predict from the estimate before it. ``HistoryNet`` reads the frame with the
compact detector's CNN and the features with a small MLP, joined before the logit; with
``frame=False`` it reads the features alone (the ablation: what the history knows by itself).
Calibration is the single-frame detector's (``safety.detector.conformal``) on the same rows, so the
recall guarantee is the same.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from airsim.infra import model_files
from airsim.infra.errors import InputError
from airsim.infra.provenance import code_version
from airsim.loop.dynamics import CONTROL_PERIOD_S, SPEED_MPS
from safety.detector.conformal import Threshold
from safety.detector.history_data import History
from safety.detector.model import DEFAULT_THRESHOLD
from safety.detector.network import INPUT_SIZE

SCHEMA = "history-detector/1"
SCALE = np.array([10.0, 30.0])  # estimates (CTE m, HE deg) to about unit spread
RESIDUAL_SCALE = np.array([0.5, 3.0])  # one step's unexplained change (m, deg) to about unit size
U_SCALE = 0.5  # yaw rates [rad/s]


def feature_count(steps: int) -> int:
    """Features of a ``steps``-period history: the estimate (2), past ones (2k), residuals (2k), yaw rates (k)."""
    return 2 + 5 * steps


def history_features(history: History, speed_mps: float = SPEED_MPS) -> np.ndarray:
    """The detector's view of each row's history: (N, 2 + 5k) float32, every part scaled to about unit size.

    The residual of step ``j`` is ``e[j+1] - e[j] - (v dt sin(HE[j]), deg(u[j] dt))``: zero when the
    estimates move as the aircraft they describe would under the yaw rates the controller chose.
    """
    e, u = np.asarray(history.estimates, np.float64), np.asarray(history.controls, np.float64)
    k = u.shape[1]
    if e.shape != (len(u), k + 1, 2) or not np.isfinite(e).all() or not np.isfinite(u).all():
        raise InputError(
            f"`history` must hold finite estimates (N, {k + 1}, 2) and yaw rates (N, {k}); got {e.shape}, {u.shape}."
        )
    dt = CONTROL_PERIOD_S
    predicted = np.stack([speed_mps * dt * np.sin(np.deg2rad(e[:, :-1, 1])), np.rad2deg(u * dt)], axis=-1)
    residual = (np.diff(e, axis=1) - predicted) / RESIDUAL_SCALE  # (N, k, 2)
    current = e[:, -1] / SCALE  # (N, 2)
    past = (e[:, :-1] - e[:, -1:]) / SCALE  # (N, k, 2)
    parts = [current, past.reshape(len(e), -1), residual.reshape(len(e), -1), u / U_SCALE]
    return np.concatenate(parts, axis=1).astype(np.float32)


class HistoryNet(nn.Module):
    """(uint8 frames (N, 3, 50, 90), features (N, F)) -> failure logits (N,); ``frame=False`` ignores the frame."""

    arch = "history"

    def __init__(
        self,
        features: int,
        frame: bool = True,
        channels: Sequence[int] = (8, 16, 32, 32),
        hidden: int = 64,
        history_hidden: int = 32,
        input_size: Sequence[int] = INPUT_SIZE,
    ) -> None:
        super().__init__()
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.frame = bool(frame)
        self.arch_kwargs: dict[str, Any] = {
            "features": int(features),
            "frame": self.frame,
            "channels": [int(c) for c in channels],
            "hidden": int(hidden),
            "history_hidden": int(history_hidden),
            "input_size": list(self.input_size),
        }
        flat = 0
        if self.frame:
            layers: list[nn.Module] = []
            c_in, (w, h) = 3, self.input_size
            for c in channels:  # strided 3x3 convolutions, as the compact detector's
                layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.ReLU()]
                c_in, w, h = c, (w + 1) // 2, (h + 1) // 2
            self.body = nn.Sequential(*layers, nn.Flatten())
            flat = c_in * h * w
        self.history = nn.Sequential(nn.Linear(features, history_hidden), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(flat + history_hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        parts = [self.history(h)]
        if self.frame:
            parts.insert(0, self.body((x.float() / 255.0 - 0.5) * 4.0 if x.dtype == torch.uint8 else x))
        return self.head(torch.cat(parts, dim=1)).squeeze(-1)  # type: ignore[no-any-return]


class HistoryDetector:
    """``score_inputs(inputs, features) -> sigma (N,)``; flags ``sigma >= threshold`` (0.5 before calibration)."""

    def __init__(
        self, model: HistoryNet, card: dict[str, Any] | None = None, calibration: Threshold | None = None
    ) -> None:
        self.model = model.eval()
        self.card = dict(card or {})
        self.calibration = calibration

    @property
    def threshold(self) -> float:
        return self.calibration.threshold if self.calibration else DEFAULT_THRESHOLD

    @torch.inference_mode()
    def score_inputs(self, inputs: np.ndarray, features: np.ndarray, batch: int = 256) -> np.ndarray:
        """``sigma`` (N,) float64 of detector inputs (N, 3, h, w) uint8 and history features (N, F)."""
        if len(inputs) != len(features):
            raise InputError(f"`features` must have one row per input ({len(inputs)}); got {len(features)}.")
        out = np.empty(len(inputs))
        for i in range(0, len(inputs), batch):
            x = torch.from_numpy(np.ascontiguousarray(inputs[i : i + batch]))
            h = torch.from_numpy(np.ascontiguousarray(features[i : i + batch], np.float32))
            out[i : i + batch] = torch.sigmoid(self.model(x, h)).double().numpy()
        return out

    def calibrated(self, calibration: Threshold) -> HistoryDetector:
        return HistoryDetector(self.model, self.card, calibration)

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """``NAME.pt`` and ``NAME.json`` at ``path``; an existing one is replaced only with ``overwrite``."""
        card = {
            **self.card,
            "schema": SCHEMA,
            "arch": HistoryNet.arch,
            "arch_kwargs": self.model.arch_kwargs,
            "calibration": self.calibration.to_json() if self.calibration else None,
            "threshold": self.threshold,
            "code_version": self.card.get("code_version") or code_version(),
        }
        return model_files.write_pair(path, self.model.state_dict(), card, overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> HistoryDetector:
        card, state = model_files.read_pair(path, SCHEMA, "history detector")
        pt, _ = model_files.pair_paths(path)
        model = model_files.build(HistoryNet, card.get("arch_kwargs", {}), pt)
        model_files.load_state(model, state, pt)
        cal = card.get("calibration")
        th = Threshold(alpha=cal["alpha"], n=cal["n"], k=cal["k"], qhat=cal["qhat"]) if cal else None
        keep = {
            k: v for k, v in card.items() if k not in {"schema", "arch_kwargs", "calibration", "threshold"}
        }
        return cls(model, keep, th)
