"""The online safety pipeline (paper §V-D): ``u = pi(I)`` if ``FD(I) = 0``, else the fallback.

Every frame the controller (VBC) and the failure detector both see the image; the fallback
(``safety.mitigation.fallback``) decides what flagged aircraft do. ``SafetyPipeline`` is a policy of
``airsim.loop.rollout.run`` (its ``decide`` hook), so rollouts record per-step flags and speeds;
``pipeline_samples`` turns the VBC's policy samples into the pipeline's, the input of the
tube solvers (``reachability.train``, ``reachability.grid_brt``).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from airsim.datasets import Dataset
from airsim.infra.errors import InputError
from airsim.loop import dynamics
from airsim.loop.rollout import Action
from reachability.policy_renders import PolicyRenders
from reachability.samples import PolicySamples
from reachability.speed.pipeline import SpeedPolicy
from safety.mitigation.fallback import Fallback, GPSFallback, SpeedFallback

Renders = Dataset | PolicyRenders  # the renders of policy samples: kept, or rendered again when read


class Detector(Protocol):
    """Anything that flags camera images (N, H, W, 3) uint8 as leading to failure (``FailureDetector``)."""

    def flag(self, images: np.ndarray) -> np.ndarray: ...


class SafetyPipeline:
    """The VBC on frames the detector passes, the fallback on frames it flags; a rollout policy.

    ``controller`` has ``act(states, images) -> (u (n,), estimates (n, 2))`` (a
    ``VisionController``) or is a callable ``controller(states, images) -> u``; ``detector``
    has ``flag(images) -> (n,) bool``. Both run on every frame. The recorded estimates are the
    ones behind the applied ``u`` (the GPS reading on a GPS-fallback frame). ``last_flags``
    holds the flags of the latest frame; rollouts record them all (``Trajectories.flags``).
    """

    needs_images = True

    def __init__(self, controller: Any, detector: Detector, fallback: Fallback) -> None:
        for name, obj, method in (("detector", detector, "flag"), ("fallback", fallback, "respond")):
            if not callable(getattr(obj, method, None)):
                raise InputError(f"`{name}` must have a `{method}` method; got {type(obj).__name__}.")
        if not (callable(getattr(controller, "act", None)) or callable(controller)):
            raise InputError(f"`controller` must have `act` or be callable; got {type(controller).__name__}.")
        self.controller = controller
        self.detector = detector
        self.fallback = fallback
        self.last_flags: np.ndarray | None = None

    @property
    def speed_mps(self) -> float:
        """The start speed [m/s]: the fallback's ``v0`` if it sets speeds, else the taxi speed."""
        return float(getattr(self.fallback, "v0", dynamics.SPEED_MPS))

    def decide(self, states: np.ndarray, images: np.ndarray, speed_mps: np.ndarray | None = None) -> Action:
        """One frame for n aircraft: VBC and detector on the images, the fallback on flagged rows."""
        if images is None:
            raise InputError("`images` must be given to a SafetyPipeline; got None.")
        x = np.asarray(states, np.float64)  # (n, 3)
        n = len(x)
        act = getattr(self.controller, "act", None)
        if act is not None:
            u, est = act(x, images)  # (n,), (n, 2)
        else:
            u, est = self.controller(x, images), np.full((n, 2), np.nan)
        flags = np.asarray(self.detector.flag(images), bool).reshape(-1)  # (n,)
        v = np.full(n, self.speed_mps) if speed_mps is None else np.asarray(speed_mps, np.float64)
        u, est, v = self.fallback.respond(x, np.asarray(u, np.float64), np.asarray(est, np.float64), flags, v)
        self.last_flags = flags
        return Action(u=u, estimates=est, speed_mps=v, flags=flags)

    def act(self, states: np.ndarray, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(u (n,) [rad/s], estimates (n, 2))`` of one frame (speeds, if any, are dropped)."""
        a = self.decide(states, images)
        assert a.estimates is not None
        return a.u, a.estimates

    def __call__(self, states: np.ndarray, images: np.ndarray) -> np.ndarray:
        return self.act(states, images)[0]


def flag_dataset(images: Renders, detector: Detector, batch_size: int = 256) -> np.ndarray:
    """The detector's flags (N,) bool over a rendered dataset, in row order."""
    parts, rows = [], []
    for b in images.batches(batch_size):
        parts.append(np.asarray(detector.flag(b.images), bool).reshape(-1))
        rows.append(b.index)
    assert np.array_equal(np.concatenate(rows), np.arange(len(images))), "batches must walk rows in order"
    return np.concatenate(parts)


def pipeline_samples(
    vbc_samples: PolicySamples,
    images: Renders,
    detector: Detector,
    fallback: GPSFallback | None = None,
    *,
    batch_size: int = 256,
) -> PolicySamples:
    """The pipeline's policy samples: the VBC's, with ``u`` replaced by the GPS fallback's on flagged images.

    ``images`` are the renders the VBC samples were made from, in the same row order
    (``reachability.policy_renders.policy_images``: the kept ``OUT/images``, or the renders made
    again from the states). The GPS noise is drawn from ``fallback`` (default ``GPSFallback()``:
    std (1 m, 1 deg), seed 0), one (2,) draw per sample in row order, for every row, so a row's
    noise does not depend on the threshold; flagged rows also carry the GPS reading as their
    estimate. The result feeds ``reachability.train`` and ``reachability.grid_brt`` unchanged: the
    pipeline's tube. The speed fallback makes speed a fourth state: its policy is ``speed_policy``.
    """
    flags = sample_flags(vbc_samples, images, detector, batch_size)  # (N,)
    threshold = getattr(detector, "threshold", None)
    return flagged_samples(vbc_samples, flags, fallback, str(images.manifest.get("digest")), threshold)


def flagged_samples(
    vbc_samples: PolicySamples,
    flags: np.ndarray,
    fallback: GPSFallback | None,
    images_digest: str,
    detector_threshold: float | None,
) -> PolicySamples:
    """``pipeline_samples`` on the detector's ``flags`` (N,) bool already taken on the renders named by ``images_digest``."""
    fb = GPSFallback() if fallback is None else fallback
    if not isinstance(fb, GPSFallback):
        raise InputError(
            f"`fallback` must be a GPSFallback (the speed fallback adds a 4th state: "
            f"safety.mitigation.speed_policy); got {type(fb).__name__}."
        )
    s, n = vbc_samples, len(vbc_samples)
    if np.shape(flags) != (n,):
        raise InputError(f"`flags` must hold one flag per sample ({n}); got shape {np.shape(flags)}.")
    u, est, _ = fb.respond(s.states, s.u, s.estimates, flags, np.full(n, dynamics.SPEED_MPS))
    return PolicySamples(
        states=s.states,
        condition=s.condition,
        condition_names=s.condition_names,
        condition_index=s.condition_index,
        estimates=est,
        u=u,
        domain=s.domain,
        grid_shape=s.grid_shape,
        config={
            "policy": "pipeline",
            "source": "pipeline_samples",
            "vbc": dict(s.config),
            "vbc_sha256": s.content_hash(),
            "images_digest": images_digest,
            "detector_threshold": detector_threshold,
            "fallback": {"kind": "gps", "std": fb.std.tolist(), "seed": fb.seed},
            "n_flagged": int(flags.sum()),
            "flagged_fraction": float(flags.mean()),
        },
    )


def sample_flags(
    vbc_samples: PolicySamples, images: Renders, detector: Detector, batch_size: int = 256
) -> np.ndarray:
    """The detector's flags (N,) on the renders of the VBC's policy samples, checked to be those renders in row order."""
    from safety.mitigation.render_flags import check_rows

    check_rows(vbc_samples, images)
    return flag_dataset(images, detector, batch_size)


def speed_policy(
    vbc_samples: PolicySamples,
    images: Renders,
    detector: Detector,
    fallback: SpeedFallback | None = None,
    *,
    batch_size: int = 256,
) -> SpeedPolicy:
    """The speed pipeline as a four-state policy: the VBC's yaw rates and the detector's flags on the same renders.

    ``fallback`` (default ``SpeedFallback()``) gives the deceleration and the start speed; its
    recovery option has no place in the tube (the paper's rule keeps the speed on safe frames).
    The result feeds ``reachability.SpeedFlowBRT`` (the exact reference) and
    ``reachability.train_speed`` (the NRT over ``(px, py, theta, v)``).
    """
    fb = SpeedFallback() if fallback is None else fallback
    if not isinstance(fb, SpeedFallback) or fb.recover:
        raise InputError(
            f"`fallback` must be a SpeedFallback without recovery (the paper's rule); got {type(fb).__name__}"
            f"{' with recover=True' if isinstance(fb, SpeedFallback) else ''}."
        )
    flags = sample_flags(vbc_samples, images, detector, batch_size)
    return SpeedPolicy.from_samples(vbc_samples, flags, fb.decel_mps2, fb.v0)
