"""The detector's flags on the VBC's policy-sample renders: from kept renders, else rendered again from the states.

Policy samples keep no renders by default (``reachability.vision_samples``); the renders are
deterministic, so the detector is shown them again: block by block on the executors
(``reachability.policy_blocks``, the samples' own render config), each worker scoring the block it
rendered. The blocks start at multiples of the detector's batch, so the scores, and the flags,
equal those on a stored dataset bit for bit. Samples that kept every render are read as before.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airsim.infra import defaults
from airsim.infra.errors import InputError
from reachability import PolicySamples


@dataclass(frozen=True)
class DetectorScores:
    """A saved failure detector's ``sigma`` (rows, 1) on a block's renders (a ``policy_blocks.Reader``)."""

    detector: str
    width = 1

    def __call__(self, images: np.ndarray) -> np.ndarray:
        from reachability.policy_blocks import worker_model
        from safety.detector import FailureDetector

        det = worker_model(("detector", self.detector), lambda: FailureDetector.load(self.detector))
        return np.asarray(det.score(images), np.float64)[:, None]  # (rows, 1)

    def digest(self) -> str:
        from airsim.infra.model_files import pair_paths

        h = hashlib.sha256()
        for p in pair_paths(self.detector):
            h.update(p.read_bytes())
        return h.hexdigest()


def check_rows(samples: PolicySamples, images: object) -> None:
    """``images`` (a dataset, or the samples' re-renders) must be ``samples``' renders in the same row order."""
    s = samples
    if len(images) != len(s):  # type: ignore[arg-type]
        raise InputError(f"`images` must hold one render per sample ({len(s)}); got {len(images)} rows.")  # type: ignore[arg-type]
    if list(images.conditions) != list(s.condition_names) or not np.array_equal(  # type: ignore[attr-defined]
        images.condition_index,  # type: ignore[attr-defined]
        s.condition_index,
    ):
        raise InputError(
            f"`images` must have the samples' conditions {s.condition_names} in row order; "
            f"got {list(images.conditions)}."  # type: ignore[attr-defined]
        )
    off = np.abs(np.asarray(images.state, np.float64) - s.states).max(axis=1) > 1e-3  # type: ignore[attr-defined]
    if off.any():
        row = int(np.argmax(off))
        raise InputError(
            f"`images` must be the samples' renders in the same row order; row {row} is state "
            f"{np.asarray(images.state[row]).tolist()} but the sample is {s.states[row].tolist()}."  # type: ignore[attr-defined]
        )


def policy_flags(
    samples_dir: str | Path,
    detector: str | Path,
    *,
    workers: int = defaults.WORKERS,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
) -> tuple[np.ndarray, str]:
    """The flags (N,) bool of the saved ``detector`` on the renders of the policy samples in ``samples_dir``, and the
    renders' digest: on the kept dataset where every render was kept, else rendered again on the executors."""
    from airsim.datasets import Dataset
    from reachability.policy_blocks import read_grid
    from reachability.policy_renders import policy_images
    from safety.detector import FailureDetector
    from safety.mitigation.pipeline import flag_dataset

    sdir = Path(samples_dir)
    samples = PolicySamples.load(sdir / "samples" if (sdir / "samples").is_dir() else sdir)
    images = policy_images(sdir)
    check_rows(samples, images)
    det = FailureDetector.load(detector)
    digest = str(images.manifest.get("digest"))
    if isinstance(images, Dataset):
        return flag_dataset(images, det), digest
    run = {"workers": workers, "executor": executor, "address": address, "progress": progress}
    with tempfile.TemporaryDirectory(prefix="flags-") as tmp:
        (scores,), _ = read_grid(images.config, [DetectorScores(str(detector))], tmp, label="flags", **run)  # type: ignore[arg-type]
    return scores[:, 0] >= det.threshold, digest  # (N,) bool, the rule of FailureDetector.flag
