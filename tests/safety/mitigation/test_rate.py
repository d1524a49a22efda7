"""The control rate of the VBC and of the pipeline, measured in the closed loop (``safety.mitigation.rate``)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.safety.mitigation.test_pipeline import DAY, ConstantVBC


class Slow:
    """Detector stub: never flags, and takes ``seconds`` a call (a detector's latency in the loop)."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def flag(self, images: np.ndarray) -> np.ndarray:
        import time

        time.sleep(self.seconds)
        return np.zeros(len(images), bool)


def test_the_control_rate_is_measured_on_the_closed_loop() -> None:
    from safety.mitigation import control_rate

    rate = control_rate(ConstantVBC(u=0.0), Slow(0.02), "KMWH", DAY, frames=10, repeats=1)
    # every pipeline step waits 20 ms on the detector: at most 50 steps a second, whatever the render costs
    assert 0 < rate["pipeline_hz"] < 50 < rate["vbc_hz"]
    assert rate["ratio"] == pytest.approx(rate["pipeline_hz"] / rate["vbc_hz"])  # one pair: its own ratio


def test_the_control_rate_ratio_is_the_median_of_paired_timings() -> None:
    from safety.mitigation import control_rate

    rate = control_rate(ConstantVBC(u=0.0), Slow(0.01), "KMWH", DAY, frames=5, repeats=5)
    assert rate["repeats"] == 5
    assert rate["ratio_q25"] <= rate["ratio"] <= rate["ratio_q75"] < 1
