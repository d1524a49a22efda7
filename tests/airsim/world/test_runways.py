"""Runway specs: the registry, validation and one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

import airsim
from airsim.infra.paths import RUNWAY_SPECS
from airsim.world.runways import RunwayError, load_spec

PAPER_RUNWAYS = {"KMWH", "KATL", "PAEI", "KEWR", "KSFO"}
UNSEEN_BY_EVERY_STAGE = {"KBOS"}  # the detector's sixth, held-out runway


def test_registry_holds_the_paper_runways_and_the_held_out_one() -> None:
    assert set(airsim.runways()) == PAPER_RUNWAYS | UNSEEN_BY_EVERY_STAGE


@pytest.mark.parametrize("name", sorted(PAPER_RUNWAYS | UNSEEN_BY_EVERY_STAGE))
def test_every_runway_spec_loads_with_domain_covering_the_runway(name: str) -> None:
    spec = airsim.runway(name)
    assert spec.name == name
    assert spec.domain_half_width_m >= spec.half_width_m > 0


def test_kmwh_has_the_papers_bounds() -> None:
    spec = airsim.runway("KMWH")
    assert (spec.half_width_m, spec.domain_half_width_m) == (10.0, 15.0)


def test_unknown_runway_lists_the_valid_ones() -> None:
    with pytest.raises(
        RunwayError, match="unknown runway 'KXYZ'; valid runways: KATL, KBOS, KEWR, KMWH, KSFO, PAEI"
    ):
        airsim.runway("KXYZ")


def test_a_copied_spec_file_is_a_new_runway(tmp_path: Path) -> None:
    text = (RUNWAY_SPECS / "KMWH.toml").read_text()
    path = tmp_path / "MINE.toml"
    path.write_text(
        text.replace('name = "KMWH"', 'name = "MINE"').replace("half_width_m = 10.0", "half_width_m = 12.0")
    )
    spec = airsim.runway(str(path))
    assert spec.name == "MINE" and spec.half_width_m == 12.0
    assert spec.digest() != airsim.runway("KMWH").digest()


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (
            'name = "X"\nhalf_width_m = -1\ndomain_half_width_m = 15\n',
            r"`half_width_m` .*greater than 0; got -1",
        ),
        (
            'name = "X"\nhalf_width_m = 10\ndomain_half_width_m = 5\n',
            r"`domain_half_width_m` must be >= `half_width_m`",
        ),
        ('name = "X"\nhalf_width_m = 10\ndomain_half_width_m = 15\ncolour = 3\n', r"`colour` Extra inputs"),
        (
            'name = "X"\nhalf_width_m = 10\ndomain_half_width_m = 15\n[pavement]\nkind = "gravel"\n',
            r"`pavement.kind`",
        ),
        ("name = \n", r"runway file .*MALFORMED.toml"),
    ],
)
def test_malformed_runway_file_is_one_line_naming_the_field(tmp_path: Path, body: str, message: str) -> None:
    path = tmp_path / "MALFORMED.toml"
    path.write_text(body)
    with pytest.raises(RunwayError, match=message) as err:
        load_spec(path)
    assert "\n" not in str(err.value)
