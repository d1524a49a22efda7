"""`policy sample --condition-range` and `tube slice --condition hour=H,cloud=C` as a user types them."""

from __future__ import annotations

from pathlib import Path

import torch

from reachability import ConditionTable, Domain, PolicySamples, Tube
from reachability.condition_design import ConditionRange
from reachability.value_net import Architecture, Normalisation, ValueNet
from tests.cli_run import cli


def test_sample_on_a_range_and_slice_a_range_tube_between_its_conditions(tmp_path: Path) -> None:
    res = cli(
        "policy", "sample", "--controller", "true", "--condition-range", "hour=17-21,cloud=0-1,n=4",
        "--grid", "3,2,3", "--out", str(tmp_path / "p"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    s = PolicySamples.load(tmp_path / "p" / "samples")
    r = ConditionRange((17.0, 21.0), (0.0, 1.0), 4)
    assert s.condition_names == r.names() and s.config["condition_range"] == r.to_json()
    torch.manual_seed(0)
    domain, table = Domain.of_runway("KMWH"), ConditionTable.of(r.names())
    net = ValueNet(Architecture(hidden=8, layers=1), Normalisation.of(domain, table, r.box))
    Tube(net, domain, table, {"condition_range": [list(b) for b in r.box]}).save(tmp_path / "tube")
    png = tmp_path / "s.png"
    res = cli(
        "tube", "slice", str(tmp_path / "tube"), "--condition", "hour=18.6,cloud=0.4", "--png", str(png)
    )
    assert res.returncode == 0, res.stderr
    assert png.stat().st_size > 0
    res = cli("tube", "slice", str(tmp_path / "tube"), "--condition", "hour=23,cloud=0.4", "--png", str(png))
    assert res.returncode != 0 and "inside its condition box" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    res = cli(
        "policy", "sample", "--controller", "true", "--condition-range", "hour=nine", "--grid", "3,2,3",
        "--out", str(tmp_path / "q"),
    )  # fmt: skip
    assert res.returncode != 0 and "hour=H0-H1,cloud=C0-C1" in res.stderr
