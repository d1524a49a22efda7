"""The day as a curve: crossing hours read off analytic shares, a sweep of a tube that fails past an hour."""

from __future__ import annotations

import numpy as np
import pytest

from airsim.infra.errors import InputError
from reachability import ConditionTable, Domain
from reachability.condition_design import ConditionRange, condition_vector
from reachability.day import crossing_hour, day_curve
from reachability.sets import ReachableSet
from reachability.vision_samples import sample_policy


def test_crossing_hour_is_the_first_after_scan_from_interpolated() -> None:
    hours = [6, 8, 10, 12, 14, 16, 18, 20]
    share = [0.3, 0.05, 0.05, 0.05, 0.05, 0.05, 0.15, 0.4]  # dawn fails too: scanned past
    assert crossing_hour(hours, share, 0.10, scan_from=12) == pytest.approx(17.0)
    assert crossing_hour(hours, share, 0.10) == 6.0
    assert crossing_hour(hours, share, 0.5, scan_from=12) is None
    with pytest.raises(InputError, match="must increase"):
        crossing_hour([6, 6], [0.1, 0.2], 0.1)


class _Dusk(ReachableSet):
    """Fails (V = -1) from px > 0 after 18 h, and from px > 5 m at any hour: a tube with a known day."""

    def __init__(self) -> None:
        self.domain, self.table = Domain.of_runway("KMWH"), ConditionTable.of(["morning-clear"])

    def check_condition(self, condition: object) -> None:
        condition_vector(condition)

    def value(self, states: np.ndarray, condition: object) -> np.ndarray:
        x = np.asarray(states, np.float64)
        edge = 0.0 if condition_vector(condition)[0] >= 18 else 5.0
        return np.where(x[:, 0] > edge, -1.0, 1.0)

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        return self.value(states, "morning-clear")


class _Edge(_Dusk):
    """The true-state tube: px > 5 m fails at every hour."""

    def value(self, states: np.ndarray, condition: object) -> np.ndarray:
        return np.where(np.asarray(states)[:, 0] > 5.0, -1.0, 1.0)


def test_day_curve_of_a_tube_that_fails_after_dusk() -> None:
    curve = day_curve(_Dusk(), [12.0, 17.0, 18.0, 20.0], [0.0], true_state=_Edge(), cells=(20, 2, 4))
    np.testing.assert_allclose(curve.failure[0.0], [0.25, 0.25, 0.5, 0.5])  # px > 5 of |px| < 10, then px > 0
    np.testing.assert_allclose(curve.vision[0.0], [0.0, 0.0, 0.25, 0.25])  # the part the true state holds
    assert crossing_hour(curve.hours, curve.failure[0.0], 0.4, 12) == pytest.approx(17.6)
    assert set(curve.to_json()) == {"hours", "failure_share", "vision_caused_share", "seconds"}


def test_samples_on_a_design_record_their_own_conditions(tmp_path: object) -> None:
    r = ConditionRange((17.0, 21.0), (0.0, 1.0), 4, seed=1)
    s = sample_policy("true", "KMWH", [], tmp_path, grid=(3, 2, 3), condition_range=r)  # type: ignore[arg-type]
    np.testing.assert_allclose(np.unique(s.condition, axis=0), np.unique(r.points(), axis=0), atol=1e-5)
    assert s.condition_names == r.names() and s.config["condition_range"] == r.to_json()
    with pytest.raises(InputError, match="must be empty with a condition range"):
        sample_policy("true", "KMWH", ["morning-clear"], tmp_path, grid=(3, 2, 3), condition_range=r)  # type: ignore[arg-type]
