"""Prediction-error labels (one of the paper's baselines): an image is a failure when its estimate steers badly.

A label generator, not a detector: it needs the true state, so it labels training or test data
and never runs in the loop. The error is measured where the closed loop feels it, in the
steering angle the P-controller commands, normalised by the steering limit::

    e = |phi(px_hat, theta_hat) - phi(px, theta)| / MAX_STEER_DEG      in [0, 2]
    phi(px, theta) = clip(-0.74 px - 0.44 theta, +-MAX_STEER_DEG)      [deg]

A large CTE error paired with a compensating HE error steers correctly and is harmless, and
errors beyond the clip change nothing, so ``e`` (not the raw (CTE, HE) error) is what decides
whether the aircraft goes where the true-state controller would. Thresholds ``tau`` such as
0.3, 0.45 and 0.6 (7.5, 11.25 and 15 deg of steering error) give labels ``e > tau``.
"""

from __future__ import annotations

import numpy as np

from airsim.camera.sensor import as_states
from airsim.infra.errors import InputError
from airsim.taxinet.controller import MAX_STEER_DEG, steering_deg


def _estimates(estimates: np.ndarray, n: int) -> np.ndarray:
    est = np.asarray(estimates, np.float64)
    if est.shape != (n, 2):
        raise InputError(
            f"`estimates` must be (CTE [m], HE [deg]) rows of shape ({n}, 2), one per state; got shape {est.shape}."
        )
    if not np.isfinite(est).all():
        raise InputError("`estimates` must be finite; got NaN or inf.")
    return est


def steering_error(estimates: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Normalised steering error ``|phi(est) - phi(true)| / MAX_STEER_DEG`` (N,) of estimates (N, 2) at states (N, 3)."""
    x = as_states(states)  # (N, 3): px [m], py [m], theta [deg]
    est = _estimates(estimates, len(x))  # (N, 2): CTE [m], HE [deg]
    phi_hat = steering_deg(est[:, 0], est[:, 1])  # (N,) [deg]
    phi = steering_deg(x[:, 0], x[:, 2])  # (N,) [deg]
    return np.abs(phi_hat - phi) / MAX_STEER_DEG


def prediction_error_labels(estimates: np.ndarray, states: np.ndarray, tau: float) -> np.ndarray:
    """Failure labels ``steering_error(estimates, states) > tau`` (N,) bool; ``tau`` in [0, 2)."""
    if not 0.0 <= tau < 2.0:
        raise InputError(f"`tau` must be in [0, 2) (a share of the steering limit); got {tau}.")
    return steering_error(estimates, states) > tau
