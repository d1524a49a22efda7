"""Run the `workbench` CLI as a user would: in this process by default (no ~4 s start-up a call), or as a process.

``cli(...)`` calls ``tools.cli.main`` with ``sys.argv`` set, from the repo root, with one torch thread, and
returns what the process would have: exit code, stdout and stderr. What a fresh process would do differently
is reproduced for the call: the logging set-up of ``main`` (the root logger's handlers are set aside, so its
``basicConfig`` writes to this stderr), Python's default warning filters with warnings printed to stderr,
the SIGTERM handler restored after. Tests about the process itself (signals, kill -9, the console script,
environment variables read at import) pass ``process=True``.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import subprocess
import sys
import traceback
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
WORKBENCH = Path(sys.executable).parent / "workbench"  # the console script pip installed


def cli(
    *args: str, timeout: float = 600, env: Mapping[str, str] | None = None, process: bool = False
) -> subprocess.CompletedProcess[str]:
    """`workbench ARGS` from the repo root: in this process, or with ``process=True`` as ``python -m tools.cli``."""
    if process:
        return subprocess.run(
            [sys.executable, "-m", "tools.cli", *args],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout,
            env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})},
        )
    return cli_here(*args, env=env)


def cli_here(
    *args: str, env: Mapping[str, str] | None = None, cwd: Path = ROOT
) -> subprocess.CompletedProcess[str]:
    """`workbench ARGS` run by its own ``main`` in this process, as a fresh process would run it."""
    from tools.cli import main

    out, err = io.StringIO(), io.StringIO()
    with _as_a_process(["workbench", *args], env or {}, cwd), _captured(out, err):
        try:
            main()
            code = 0
        except SystemExit as done:
            code = _exit_code(done.code, err)
        except Exception:  # a bug: the traceback on stderr and exit code 1, as Python gives a process
            traceback.print_exc(file=err)
            code = 1
    return subprocess.CompletedProcess(["workbench", *args], code, out.getvalue(), err.getvalue())


def _exit_code(code: object, err: io.StringIO) -> int:
    """The exit status ``sys.exit(code)`` gives a process: a non-integer is printed and gives 1."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=err)
    return 1


@contextlib.contextmanager
def _captured(out: io.StringIO, err: io.StringIO) -> Iterator[None]:
    """stdout and stderr into ``out`` and ``err``."""
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        yield


# Python's default warning filters (a process without -W or PYTHONWARNINGS), which pytest replaces
_DEFAULT_FILTERS: list[tuple[str, type[Warning], str]] = [
    ("default", DeprecationWarning, "__main__"),
    ("ignore", DeprecationWarning, ""),
    ("ignore", PendingDeprecationWarning, ""),
    ("ignore", ImportWarning, ""),
    ("ignore", ResourceWarning, ""),
]


def _show_on_stderr(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: object = None,
    line: str | None = None,
) -> None:
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


@contextlib.contextmanager
def _as_a_process(argv: list[str], env: Mapping[str, str], cwd: Path) -> Iterator[None]:
    """``argv``, ``env`` and ``cwd`` for one call, and what it changes (logging, threads, signals) put back after."""
    import torch

    saved_argv, saved_cwd = sys.argv, os.getcwd()
    saved_env = {k: os.environ.get(k) for k in env}
    root = logging.getLogger()
    saved_handlers, saved_level = root.handlers[:], root.level
    saved_threads = torch.get_num_threads()
    saved_sigterm = signal.getsignal(signal.SIGTERM)
    sys.argv = argv
    os.environ.update(env)
    os.chdir(cwd)
    root.handlers.clear()  # so main's logging.basicConfig installs its own handler, on this stderr
    torch.set_num_threads(1)  # as OMP_NUM_THREADS=1 gives a process
    try:
        with warnings.catch_warnings():
            warnings.resetwarnings()
            for action, category, module in reversed(_DEFAULT_FILTERS):
                warnings.filterwarnings(action, category=category, module=module)
            warnings.showwarning = _show_on_stderr
            yield
    finally:
        signal.signal(signal.SIGTERM, saved_sigterm)
        torch.set_num_threads(saved_threads)
        for h in root.handlers:
            if h not in saved_handlers:
                h.close()
        root.handlers[:] = saved_handlers
        root.setLevel(saved_level)
        os.chdir(saved_cwd)
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        sys.argv = saved_argv


def run_here(monkeypatch: Any, capsys: Any, *args: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``workbench ARGS`` through the console entry point, in this process,
    with pytest's own capture (``capsys``) and ``sys.argv`` patched (``monkeypatch``): the light form of ``cli``."""
    from tools.cli import main

    monkeypatch.setattr(sys, "argv", ["workbench", *args])
    capsys.readouterr()
    try:
        main()
        rc = 0
    except SystemExit as err:
        rc = err.code if isinstance(err.code, int) else (0 if err.code is None else 1)
    out, err_text = capsys.readouterr()
    return rc, out, err_text
