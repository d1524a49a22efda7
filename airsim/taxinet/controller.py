"""The TaxiNet P-controller and the policies built on it: vision, true state and noisy state (GPS).

Control law (the paper's TaxiNet P-controller), from estimated cross-track error ``px_hat`` [m] and heading error
``theta_hat`` [deg]::

    phi = clip(-0.74 px_hat - 0.44 theta_hat, -MAX_STEER_DEG, MAX_STEER_DEG)   [deg]
    u   = tan(phi)                                                            [rad/s]

``u`` is the yaw rate ``(v / L) tan(phi)`` with ``v / L = 1`` (5 m/s, 5 m wheelbase). The
steering limit ``MAX_STEER_DEG = 25`` (the paper is silent on it) keeps ``u`` finite,
``|u| <= tan(25 deg) = 0.466 rad/s = 26.7 deg/s``, for any network output.

Every policy is called ``policy(states, images) -> u`` with states (N, 3) and images
(N, H, W, 3) uint8 or None; ``act`` returns ``(u, estimates)``. A policy whose
``needs_images`` is False is never given images, so a rollout renders nothing for it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from airsim.camera.sensor import as_states
from airsim.infra.errors import InputError
from airsim.taxinet.networks import TaxiNetwork, architecture

GAIN_CTE_DEG_PER_M = 0.74  # steering per metre of cross-track error [deg/m]
GAIN_HE = 0.44  # steering per degree of heading error [deg/deg]
MAX_STEER_DEG = 25.0  # |phi| limit [deg]


def steering_deg(cte_m: np.ndarray, he_deg: np.ndarray) -> np.ndarray:
    """Steering angle ``phi = clip(-0.74 cte - 0.44 he, +-MAX_STEER_DEG)`` [deg], elementwise."""
    phi = -GAIN_CTE_DEG_PER_M * np.asarray(cte_m, np.float64) - GAIN_HE * np.asarray(he_deg, np.float64)
    return np.clip(phi, -MAX_STEER_DEG, MAX_STEER_DEG)


def p_control(estimates: np.ndarray) -> np.ndarray:
    """Yaw rate ``u = tan(phi)`` [rad/s] (N,) of estimates (N, 2) = (CTE [m], HE [deg])."""
    est = np.asarray(estimates, np.float64)
    if est.ndim != 2 or est.shape[1] != 2:
        raise InputError(f"`estimates` must be (CTE, HE) rows of shape (N, 2); got shape {est.shape}.")
    if not np.isfinite(est).all():
        raise InputError("`estimates` must be finite; got NaN or inf from the estimator.")
    return np.tan(np.deg2rad(steering_deg(est[:, 0], est[:, 1])))


class StateController:
    """P-controller on the true state: estimates are ``(px, theta)`` themselves."""

    needs_images = False

    def estimate(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        """(CTE [m], HE [deg]) of states (N, 3): (N, 2)."""
        return as_states(states)[:, [0, 2]].copy()

    def act(self, states: np.ndarray, images: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(u (N,) [rad/s], estimates (N, 2))``."""
        est = self.estimate(states, images)
        return p_control(est), est

    def control(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        """Yaw rates u (N,) [rad/s]."""
        return self.act(states, images)[0]

    def __call__(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        return self.control(states, images)


class TrueStateController(StateController):
    """The P-controller on the true ``(px, theta)``: the ideal of every estimator."""


class NoisyStateController(StateController):
    """GPS fallback: the P-controller on ``(px, theta) + N(0, diag(std^2))`` (the paper: ``std = (1 m, 1 deg)``).

    The noise comes from one seeded generator, drawn per call in batch order, so the same
    seed and the same sequence of calls give the same controls.
    """

    def __init__(self, std: Sequence[float] = (1.0, 1.0), seed: int = 0) -> None:
        self.std = np.asarray(std, np.float64).reshape(2)
        if (self.std < 0).any():
            raise InputError(f"`std` must be >= 0 (m, deg); got {tuple(self.std)}.")
        self.rng = np.random.default_rng(seed)

    def estimate(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        true = super().estimate(states)
        return true + self.rng.standard_normal(true.shape) * self.std  # (N, 2)


# The state policies known by name (``workbench rollout --controller NAME``): name -> factory of a seed.
NAMED_POLICIES: dict[str, Callable[[int], StateController]] = {
    "true": lambda seed: TrueStateController(),  # the P-controller on the true state
    "gps": lambda seed: NoisyStateController(
        seed=seed
    ),  # ... on (px, theta) + N(0, I): the GPS fallback's law
}


def named_policy(name: str, seed: int = 0) -> StateController:
    """The state policy registered as ``name``; an unknown name lists the valid ones."""
    if name not in NAMED_POLICIES:
        raise InputError(f"`policy` must be one of {', '.join(NAMED_POLICIES)}; got {name!r}.")
    return NAMED_POLICIES[name](seed)


class VisionController:
    """TaxiNet: ``(px_hat, theta_hat) = net(features(I))``, then the P-controller.

    ``estimate(images) -> (N, 2)`` [m, deg]; ``control(images) -> (N,)`` [rad/s]. ``card`` is
    the model card it was loaded with (architecture, normalisation, metrics), if any.
    """

    needs_images = True

    def __init__(
        self,
        model: TaxiNetwork,
        card: dict[str, Any] | None = None,
        device: str | torch.device = "cpu",
        batch_size: int = 512,
    ) -> None:
        if batch_size < 1:
            raise InputError(f"`batch_size` must be >= 1; got {batch_size}.")
        self.arch = architecture(model.arch)
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.card = dict(card or {})
        self.batch_size = batch_size

    @torch.inference_mode()
    def estimate(self, images: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        """(CTE [m], HE [deg]) (N, 2) float64 of camera images (N, H, W, 3) uint8."""
        if images is None:
            raise InputError("`images` must be given to a VisionController; got None.")
        feats = self.arch.features(images)  # (N, *feature_shape)
        out = np.empty((len(feats), 2), np.float64)
        for i in range(0, len(feats), self.batch_size):
            x = torch.from_numpy(feats[i : i + self.batch_size]).to(self.device)  # (B, *feature_shape)
            out[i : i + self.batch_size] = self.model(x).double().cpu().numpy()  # (B, 2)
        return out

    def act(self, states: np.ndarray | None, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(u (N,) [rad/s], estimates (N, 2))`` from the images; the states are not looked at."""
        est = self.estimate(images)
        return p_control(est), est

    def control(self, images: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        """Yaw rates u (N,) [rad/s] from camera images (N, H, W, 3) uint8."""
        return self.act(states, images)[0]

    def __call__(self, states: np.ndarray | None, images: np.ndarray) -> np.ndarray:
        return self.control(images)
