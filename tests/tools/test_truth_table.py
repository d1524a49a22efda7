"""The truth table: tubes side by side on the same rollouts, where a wrong tube shows as a wrong row."""

from __future__ import annotations

from airsim.taxinet import TrueStateController
from reachability import flow_brt, sample_state_policy, verify
from reachability.verify import rescore
from tools.truth import COMPACT_HEADERS, HEADERS, compact_row, truth_rows


def test_the_exact_reference_of_the_rolled_policy_matches_its_rollouts_and_a_shifted_tube_does_not() -> None:
    samples = sample_state_policy(TrueStateController(), "KMWH", ["morning-clear"], grid=(41, 3, 41))
    exact = flow_brt(samples)
    ver = verify(exact, TrueStateController(), n=300, seed=0)
    scored = {"exact": ver, "optimistic": rescore(exact.at_level(-2.0), ver)}
    rows = truth_rows(scored, ["morning-clear"])
    assert [r[1] for r in rows] == ["exact", "optimistic"] and all(len(r) == len(HEADERS) for r in rows)
    good, bad = scored["exact"].checks["morning-clear"], scored["optimistic"].checks["morning-clear"]
    assert rows[0][2] == rows[1][2]  # the same rollouts: the same failed starts
    assert (
        good.iou >= 0.8 and good.false_safe <= 1
    )  # the policy's own exact tube is the truth, up to sampling
    assert bad.false_safe >= 5 and bad.iou < good.iou  # 2 m of optimism shows on the same rollouts
    assert len(compact_row("morning-clear", "exact", good)) == len(COMPACT_HEADERS)
