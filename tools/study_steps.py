"""One stage's turn in a study run: its record as found, reused as it is, or the stage run and recorded.

``tools.study.run_study`` walks the stages in order and, for each, decides which of these it is;
the record (``<run>/<stage>/stage.json``) carries the stage's key, config, result, the hashes of
its artifacts and the digests of the inputs it read, so a later run can tell what changed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from airsim.infra.provenance import write_json_atomic
from tools import artifacts
from tools.costs import StageMeter
from tools.report import StageResult
from tools.stages.base import Context, Stage, StudyError
from tools.study_links import unlink_before_rerun

__all__ = ["Turn", "reuse_for_only", "reuse_if_unchanged", "run_and_record"]


@dataclass
class Turn:
    """A stage's turn: the stage, the run, its key, the upstream digests, and its record as found (read on creation)."""

    stage: Stage
    run_dir: Path
    key: str
    outputs: dict[str, str]  # stage -> digest of its artifacts' records (what its dependents read)
    prev: dict[str, Any] | None = field(init=False)
    unreadable: str | None = field(init=False)  # why the record cannot be read (None: read, or absent)

    def __post_init__(self) -> None:
        self.prev, self.unreadable = artifacts.read_record(self.record)

    @property
    def sdir(self) -> Path:
        return self.run_dir / self.stage.name

    @property
    def record(self) -> Path:
        return self.sdir / "stage.json"

    @property
    def done(self) -> bool:
        return self.prev is not None and self.prev.get("status") == "done"

    def done_as(self, key: str) -> bool:
        """Whether the record is of a finished run of this very config and inputs (``key``)."""
        return self.done and self.prev is not None and self.prev.get("key") == key

    def inputs(self) -> dict[str, str]:
        """The digests of what the stage reads, as its record keeps them."""
        return {n: self.outputs[n] for n in self.stage.needs}

    def reused(self) -> tuple[StageResult, str]:
        """The recorded result and its artifacts' digest; a record made before the checks gains them."""
        prev = self.prev
        assert prev is not None
        if artifacts.RECORD_KEY not in prev or "inputs" not in prev:  # recorded before the checks
            prev.setdefault(
                artifacts.RECORD_KEY,
                artifacts.record_artifacts(self.run_dir, prev["result"].get("artifacts", {})),
            )
            prev.setdefault("inputs", self.inputs())
            write_json_atomic(self.record, prev)
        return StageResult.from_json(prev["result"]), artifacts.digest(prev[artifacts.RECORD_KEY])


def reuse_for_only(turn: Turn, only: list[str]) -> tuple[StageResult, str]:
    """A stage ``--only`` leaves out: its recorded result, which must be done and whole (else a one-line refusal)."""
    why = turn.unreadable or (None if turn.done else "it is not done")
    if why is None and turn.prev is not None:
        why = artifacts.stale(turn.run_dir, turn.sdir, turn.prev)
    if why or turn.prev is None:
        raise StudyError(
            f"`--only {','.join(only)}` needs stage `{turn.stage.name}` done and whole ({why}); "
            "run the study without --only."
        )
    hashes = turn.prev.get(artifacts.RECORD_KEY)
    if hashes is None:  # recorded before the checks
        hashes = artifacts.record_artifacts(turn.run_dir, turn.prev["result"].get("artifacts", {}))
    return StageResult.from_json(turn.prev["result"]), artifacts.digest(hashes)


def reuse_if_unchanged(turn: Turn, ran: list[str]) -> str | None:
    """Why a done stage of the same key must run again (its artifacts or inputs changed), or None: reuse it."""
    assert turn.prev is not None
    return artifacts.stale(turn.run_dir, turn.sdir, turn.prev) or artifacts.changed_input(
        turn.prev, turn.stage.needs, turn.outputs, ran
    )


def run_and_record(
    turn: Turn,
    cfg: BaseModel,
    sweep: list[tuple[str, BaseModel]] | None,
    upstream: dict[str, StageResult],
    console: Any,
) -> tuple[StageResult, str]:
    """Run the stage (each swept value, if ``sweep``) under a cost meter and write its record; the result and digest."""
    unlink_before_rerun(turn.sdir, turn.prev)  # a folder taken from the parent's run is not written through
    turn.sdir.mkdir(parents=True, exist_ok=True)
    with StageMeter(turn.sdir) as meter:
        if sweep is not None:
            res = _run_sweep(turn.stage, sweep, turn.run_dir, turn.sdir, upstream, console)
        else:
            res = turn.stage.run(cfg, Context(turn.run_dir, turn.sdir, upstream))
    for k, v in meter.metrics().items():
        res.metrics.setdefault(k, v)
    hashes = artifacts.record_artifacts(turn.run_dir, res.artifacts)
    write_json_atomic(
        turn.record,
        {
            "key": turn.key,
            "status": "done",
            "config": cfg.model_dump(mode="json"),
            "result": res.to_json(),
            artifacts.RECORD_KEY: hashes,
            "inputs": turn.inputs(),
        },
    )
    return res, artifacts.digest(hashes)


def _run_sweep(
    st: Stage,
    variants: list[tuple[str, BaseModel]],
    run_dir: Path,
    sdir: Path,
    upstream: dict[str, StageResult],
    console: Any,
) -> StageResult:
    """Run one stage per swept value into ``<stage>/<param=value>/``; the first value feeds later stages."""
    results = []
    for label, cfg in variants:
        console.print(f"  {st.name} {label}")
        vdir = sdir / label
        vdir.mkdir(parents=True, exist_ok=True)
        results.append(st.run(cfg, Context(run_dir, vdir, upstream)))
    first = results[0]
    numeric = [k for k, v in first.metrics.items() if isinstance(v, int | float) and not isinstance(v, bool)]
    rows = [
        [label, *[r.metrics.get(k, "") for k in numeric]]
        for (label, _), r in zip(variants, results, strict=True)
    ]
    first.tables.insert(
        0,
        (
            f"sweep over {variants[0][0].split('=')[0]} (later stages use {variants[0][0]})",
            ["variant", *numeric],
            rows,
        ),
    )
    for (label, _), r in list(zip(variants, results, strict=True))[1:]:
        first.figures += [(f"{title} ({label})", rel) for title, rel in r.figures]
    first.notes.insert(0, f"Swept: {', '.join(label for label, _ in variants)}.")
    return first
