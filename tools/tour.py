"""Run the CLI tour (docs/cli.md) as written: every command in order, in a scratch folder, each checked to exit 0.

The tour is the one ```bash block of ``docs/cli.md``; its commands are already at their tiny
sizes, so nothing is substituted. A command is a line, with ``\\`` continuations joined and
comments dropped. The run stops at the first command that exits non-zero, naming it and
showing the end of its output (`make tour`; CI runs it after `make test`).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from airsim.infra.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "cli.md"
_FENCE = re.compile(r"^```bash\s*$\n(.*?)^```\s*$", re.MULTILINE | re.DOTALL)
_COMMENT = re.compile(r"(^|\s)#.*$")


@dataclass(frozen=True)
class Step:
    """One command of the tour and the line of the doc it starts on."""

    line: int
    command: str


def tour_block(text: str) -> tuple[int, str]:
    """(first line number, body) of the one ```bash block of ``text``; anything else is an ``InputError``."""
    blocks = list(_FENCE.finditer(text))
    if len(blocks) != 1:
        raise InputError(f"the tour must be exactly one ```bash block; got {len(blocks)}.")
    return text.count("\n", 0, blocks[0].start(1)) + 1, blocks[0].group(1)


def shell_commands(body: str, first_line: int = 1) -> list[Step]:
    """The commands of a shell block: comments dropped, ``\\`` continuations joined, blank lines skipped."""
    steps: list[Step] = []
    parts: list[str] = []
    start = first_line
    for i, raw in enumerate(body.splitlines(), start=first_line):
        code = _COMMENT.sub("", raw).rstrip()
        if not parts:
            start = i
        if code.endswith("\\"):
            parts.append(code[:-1].strip())
            continue
        parts.append(code.strip())
        command = " ".join(p for p in parts if p)
        parts = []
        if command:
            steps.append(Step(start, command))
    if parts:
        raise InputError(
            f"the tour's command at line {start} ends in a `\\` continuation with nothing after it."
        )
    return steps


def tour_steps(doc: Path = DOC) -> list[Step]:
    """The tour's commands, in order, from ``doc``."""
    first, body = tour_block(doc.read_text())
    return shell_commands(body, first)


def _environment() -> dict[str, str]:
    """This interpreter's scripts first on PATH (the `workbench` it installed), offscreen GL by default."""
    bin_dir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": os.pathsep.join([bin_dir, os.environ.get("PATH", "")])}
    env.setdefault("MUJOCO_GL", "egl")
    return env


def run_tour(steps: list[Step], work: Path, *, tail: int = 40) -> int:
    """Run ``steps`` in ``work``, one after the other; returns 0, or the exit code of the first that failed."""
    env = _environment()
    t_all = time.perf_counter()
    for n, step in enumerate(steps, start=1):
        print(f"[{n}/{len(steps)}] {step.command}", flush=True)
        t0 = time.perf_counter()
        res = subprocess.run(
            ["bash", "-c", step.command], cwd=work, env=env, capture_output=True, text=True, check=False
        )
        took = time.perf_counter() - t0
        if res.returncode != 0:
            out = (res.stdout + res.stderr).strip().splitlines()[-tail:]
            print("\n".join(f"    {line}" for line in out), file=sys.stderr)
            print(
                f"tour: command {n} of {len(steps)} (docs/cli.md line {step.line}) exited {res.returncode} "
                f"after {took:.1f} s: {step.command}",
                file=sys.stderr,
            )
            return res.returncode
        print(f"    ok ({took:.1f} s)", flush=True)
    print(f"tour: all {len(steps)} commands exited 0 in {time.perf_counter() - t_all:.0f} s ({work})")
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m tools.tour [--doc FILE] [--work DIR] [--keep]`: run the tour, exit non-zero at the first failure."""
    ap = argparse.ArgumentParser(prog="python -m tools.tour", description=__doc__.splitlines()[0])
    ap.add_argument("--doc", type=Path, default=DOC, help="the page holding the tour (default: docs/cli.md)")
    ap.add_argument("--work", type=Path, help="run in this folder and keep it (default: a scratch folder)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder")
    ap.add_argument("--list", action="store_true", help="print the commands and run nothing")
    args = ap.parse_args(argv)
    steps = tour_steps(args.doc)
    if args.list:
        print("\n".join(s.command for s in steps))
        return 0
    if args.work is not None:
        args.work.mkdir(parents=True, exist_ok=True)
        return run_tour(steps, args.work.resolve())
    work = Path(tempfile.mkdtemp(prefix="workbench-tour-"))
    rc = run_tour(steps, work)
    if rc == 0 and not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    elif rc:
        print(f"tour: its files are kept in {work}", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())
