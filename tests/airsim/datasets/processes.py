"""Driving the real console script as a process group: start it, stop it whole, find its workers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
WORKBENCH = Path(sys.executable).parent / "workbench"


def interruptible() -> None:
    """In the child: Ctrl-C at its default, even where pytest runs as a background job (which ignores it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [str(WORKBENCH), *args], cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        start_new_session=True, preexec_fn=interruptible,
    )  # fmt: skip


def stop_group(pgid: int, timeout: float = 30.0) -> None:
    """SIGSTOP a process group and wait until every member is stopped: the signal is only queued when
    ``killpg`` returns, and a worker still running on the other core can rename a chunk into place after it."""
    os.killpg(pgid, signal.SIGSTOP)
    deadline = time.time() + timeout
    while time.time() < deadline:
        states = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:  # gone meanwhile
                continue
            if int(fields[2]) == pgid:  # fields after the name: state, ppid, pgrp
                states.append(fields[0])
        if states and all(st in "Tt" for st in states):
            return
        time.sleep(0.02)
    raise AssertionError(f"process group {pgid} did not stop within {timeout} s")


def alive(pids: list[int]) -> list[int]:
    out = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split()[2]
        except FileNotFoundError:
            continue
        if state != "Z":
            out.append(pid)
    return out


def wait_for_units(out: Path, proc: subprocess.Popen[str], k: int) -> None:
    deadline = time.time() + 180
    while proc.poll() is None and time.time() < deadline and len(list(out.glob("done/*.json"))) < k:
        time.sleep(0.05)
    assert proc.poll() is None, "the render ended before it could be stopped"


def workers_of(pid: int) -> list[int]:
    res = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return [int(p) for p in res.stdout.split()]
