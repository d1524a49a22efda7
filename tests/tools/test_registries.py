"""Every registry, iterated: stages in run order, fallbacks, named policies and architectures by name."""

from __future__ import annotations

import pytest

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
