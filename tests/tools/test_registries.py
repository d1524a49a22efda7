"""Every registry, iterated: stages in run order, fallbacks, named policies and architectures by name."""

from __future__ import annotations

import numpy as np
import pytest

from airsim.infra.errors import InputError
from tools.stages import STAGES, stages

NAMES = [s.name for s in STAGES]


@pytest.mark.parametrize("st", STAGES, ids=NAMES)
def test_every_stage_validates_its_default_config_and_runs_after_what_it_needs(st) -> None:  # type: ignore[no-untyped-def]
    cfg = st.config()
    assert st.config.model_validate(cfg.model_dump(mode="json")) == cfg
    assert st.doc and st.run.__name__ == f"run_{st.name}"
    for need in st.needs:
        assert need in NAMES and NAMES.index(need) < NAMES.index(st.name), (st.name, need)


def test_stage_names_are_unique_and_the_lookup_keeps_the_run_order() -> None:
    assert len(set(NAMES)) == len(NAMES)
    assert list(stages()) == NAMES


def test_every_fallback_is_made_by_name_and_an_unknown_name_lists_them() -> None:
    from safety.mitigation import FALLBACKS, fallback

    states = np.array([[2.0, 120.0, 5.0], [-3.0, 150.0, -8.0]])
    u, est, v = np.zeros(2), np.zeros((2, 2)), np.full(2, 5.0)
    flags = np.array([True, False])
    for name in FALLBACKS:
        u2, est2, v2 = fallback(name, seed=1).respond(states, u, est, flags, v)
        assert u2.shape == (2,) and est2.shape == (2, 2) and v2.shape == (2,)
        assert u2[1] == 0.0 and v2[1] <= 5.0  # an unflagged aircraft keeps the VBC's steering
        assert u2[0] != 0.0 or v2[0] < 5.0  # a flagged one gets the fallback's steering or speed
    with pytest.raises(InputError, match="`fallback` must be one of gps, speed; got 'brakes'"):
        fallback("brakes")


def test_every_named_policy_is_made_by_name_and_gps_is_the_gps_fallbacks_law() -> None:
    from airsim.loop.jobs import make_policy
    from airsim.taxinet.controller import NAMED_POLICIES
    from safety.mitigation import fallback

    states = np.array([[2.0, 120.0, 5.0], [-3.0, 150.0, -8.0]])
    for name in NAMED_POLICIES:
        u, est = make_policy(name, seed=4).act(states)
        assert u.shape == (2,) and est.shape == (2, 2) and np.isfinite(u).all()
    u_policy, _ = make_policy("gps", seed=4).act(states)
    u_fallback, _, _ = fallback("gps", seed=4).respond(
        states, np.zeros(2), np.zeros((2, 2)), np.ones(2, bool), np.full(2, 5.0)
    )
    assert np.array_equal(u_policy, u_fallback)  # one meaning of "gps" everywhere
    with pytest.raises(InputError, match="must be one of true, gps or a saved controller"):
        make_policy("autopilot")


def test_every_architecture_builds_and_an_unknown_name_lists_them() -> None:
    from airsim.taxinet.networks import ARCHITECTURES, architecture, build

    for name in ARCHITECTURES:
        net = build(name)
        assert net.arch == name and sum(p.numel() for p in net.parameters()) > 0
    with pytest.raises(InputError, match="`arch` must be one of"):
        architecture("resnet")
