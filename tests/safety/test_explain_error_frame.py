"""The attribution keeps where each failure's estimate first went wrong: the true state and what the network read."""

from __future__ import annotations

import pytest

from safety.explain import explain
from tests.safety.sky_fooled import BIAS_M, SkyFooled

TINY = (64, 36)


def test_the_error_frame_holds_the_start_and_the_biased_estimate_read_there() -> None:
    start = (-3.0, 120.0, 5.0)
    att = explain(
        SkyFooled(), "KMWH", "morning-clear", [start], remove=("sky",), horizon_s=6.0, resolution=TINY
    )
    (s,) = att.starts
    assert s.failed and s.error_step == 0
    assert s.error_state == pytest.approx(start)  # the bias is there from the first frame
    assert s.error_estimate == pytest.approx((start[0] + BIAS_M, start[2]))
    assert att.to_json()["starts"][0]["error_estimate"] == pytest.approx([start[0] + BIAS_M, start[2]])
