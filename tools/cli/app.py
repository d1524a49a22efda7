"""The `workbench` app, its console, and `main`: user mistakes become one line and exit code 2.

User mistakes (unknown names, bad values, bad files) end in one line on stderr and exit code 2;
a traceback means a bug.
"""

from __future__ import annotations

import importlib
import logging
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import typer
from rich.console import Console

from airsim.infra.errors import InputError, WorkbenchError

MARKUP = None  # help text is plain: a unit in brackets ("[m/s^2]") is shown, not taken for rich markup
app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=MARKUP,
    help="Runway workbench: safety of vision-based controllers.",
)
console = Console(soft_wrap=True)  # long paths stay on one line
PACKAGE = "runway-workbench"  # the distribution's name (pyproject.toml)


def version() -> str:
    """The installed distribution's version (importlib.metadata), or "unknown" outside an install."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version(PACKAGE)
    except PackageNotFoundError:
        return "unknown (not installed)"


def _show_version(value: bool) -> None:
    if value:
        console.print(f"{PACKAGE} {version()}")
        raise typer.Exit(0)


@app.callback()
def _options(
    show_version: bool = typer.Option(
        False, "--version", is_eager=True, callback=_show_version, help="print the version and exit"
    ),
) -> None:
    """The options before any command (`--version`)."""


class Default:
    """An option's default read from the module that owns it, only when needed (a run or a help page).

    Click calls a callable default when an option is left out; typer's help shows ``str()`` of it:
    the value (``0.005``), never the constant's name, without importing torch at start-up.
    """

    def __init__(self, module: str, name: str) -> None:
        self.module, self.name = module, name

    def __call__(self) -> Any:
        return getattr(importlib.import_module(self.module), self.name)

    def __str__(self) -> str:
        return str(self())

    def __repr__(self) -> str:
        return f"Default({self.module}.{self.name})"


class Chosen:
    """A default another option chooses (a preset, an architecture): None when parsed, each choice's value in help.

    ``values`` returns ``{choice: value}``, called only for a help page; the command fills the
    option left out (None) from the choice it was given.
    """

    def __init__(self, option: str, values: Callable[[], dict[str, Any]]) -> None:
        self.option, self.values = option, values

    def __call__(self) -> None:
        return None

    def __str__(self) -> str:
        shown = ", ".join(
            f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in self.values().items()
        )
        return f"by {self.option}: {shown}"


class UserError(InputError):
    """A mistake in the command line or an input file: reported in one line."""


def _user_errors() -> tuple[type[BaseException], ...]:
    """The project's own error types (raised by its validators) and pydantic's: user mistakes, one line.

    Anything else (a ``ValueError`` from numpy, a ``KeyError``) is a bug and keeps its traceback.
    """
    from pydantic import ValidationError

    return (WorkbenchError, ValidationError)


def _usage_errors() -> tuple[type[BaseException], ...]:
    """The command line's own usage errors: typer >= 0.29 bundles click, older typer uses click itself."""
    found: list[type[BaseException]] = []
    bundled = getattr(typer, "TyperException", None)
    if isinstance(bundled, type):
        found.append(bundled)
    try:
        import click

        found.append(click.ClickException)
    except ImportError:  # typer without click
        pass
    return tuple(found)


INTERRUPTED = 130  # the exit code typer returns for Ctrl-C (its KeyboardInterrupt becomes Exit(130))
_signals: list[int] = []  # the stopping signals received


def _on_sigterm(signum: int, frame: Any) -> None:
    """SIGTERM stops a run as cleanly as Ctrl-C: the same KeyboardInterrupt unwinds it."""
    _signals.append(signum)
    raise KeyboardInterrupt()


RESUME = "interrupted; run the same command again to resume."
_on_interrupt: list[str] = []  # what a command that cannot resume says instead (``cannot_resume``)


def cannot_resume(line: str) -> None:
    """Say ``line`` instead of the resume hint if this command is interrupted: for work that cannot resume."""
    _on_interrupt.append(line)


def _interrupted() -> NoReturn:
    print(_on_interrupt[-1] if _on_interrupt else RESUME, file=sys.stderr, flush=True)
    sys.exit(128 + signal.SIGTERM if signal.SIGTERM in _signals else INTERRUPTED)


REPORT_FILES = ("report.md", "metrics.json", "*.png", "baselines")  # what a command's report folder holds


def show_result(res: Any, out: Path, title: str, section: str) -> Path:
    """Print a command's tables and write ``out/report.md`` and ``out/metrics.json`` (figures relative to ``out``)."""
    import json

    from rich.table import Table

    from tools.report import write_report

    res.figures = [(t, str(Path(f).resolve().relative_to(out.resolve()))) for t, f in res.figures]
    (out / "metrics.json").write_text(json.dumps(res.metrics, indent=2))
    report = write_report(out / "report.md", title, {section: res})
    for name, cols, rows in res.tables:
        table = Table(*cols, title=name)
        for r in rows:
            table.add_row(*(str(v) for v in r))
        console.print(table)
    console.print(f"report: {report}")
    return report


def at_least(**bounds: tuple[float, float]) -> None:
    """Refuse, before any work, an option below its bound: ``at_least(verify_n=(value, 1))`` -> "`--verify-n` must be >= 1; got 0."."""
    for name, (value, low) in bounds.items():
        if value < low:
            raise UserError(f"`--{name.replace('_', '-')}` must be >= {low:g}; got {value:g}.")


def validation_line(err: BaseException) -> str:
    """One line from a pydantic ValidationError: the field, the rule and the value."""
    from airsim.infra.errors import one_line

    return one_line(err)  # type: ignore[arg-type]


def _usage_line(err: BaseException, argv: list[str]) -> str:
    """One line of a command-line usage error: what was wrong, the value given, and where help is."""
    fmt = getattr(err, "format_message", None)
    text = " ".join((fmt() if callable(fmt) else str(err)).split()).rstrip(".")
    param = getattr(err, "param", None)
    for opt in getattr(param, "opts", None) or []:
        if opt in argv[:-1] and "got" not in text:
            text += f"; got {argv[argv.index(opt) + 1]!r}"
            break
    ctx = getattr(err, "ctx", None)
    path = getattr(ctx, "command_path", None) or "workbench"
    return f"error: {text} (see `{path} --help`)."


def add_deprecated_name(group: typer.Typer, old: str, new: str) -> None:
    """Register ``group`` under its old name too, for one release: hidden, the same commands, one line on stderr."""

    def warn() -> None:
        print(
            f"warning: `workbench {old}` is deprecated; use `workbench {new}` (same commands).",
            file=sys.stderr,
        )

    app.add_typer(
        group,
        name=old,
        callback=warn,
        hidden=True,
        help=f"Deprecated name of `workbench {new}` (removed in the next release).",
    )


def commands() -> typer.Typer:
    """The app with every command group loaded (each module adds its commands to ``app``)."""
    from tools.cli import controller, detector, explain, mitigation, runs, sim, tube  # noqa: F401

    return app


def main() -> None:
    """Run the app, turning user mistakes into one line and exit code 2, and SIGTERM into Ctrl-C."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    signal.signal(signal.SIGTERM, _on_sigterm)
    _on_interrupt.clear()
    user_errors = _user_errors()
    usage_errors = _usage_errors()
    try:
        rc = app(standalone_mode=False)  # click returns an Exit's code instead of raising it here
        if rc == INTERRUPTED:
            _interrupted()
        if isinstance(rc, int) and rc:
            sys.exit(rc)
    except user_errors as err:
        msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if type(err).__name__ == "ValidationError":
            msg = validation_line(err)
        print(f"error: {msg}", file=sys.stderr)
        sys.exit(2)
    except (typer.Abort, KeyboardInterrupt):
        _interrupted()
    except typer.Exit as err:
        if err.exit_code == INTERRUPTED:
            _interrupted()
        sys.exit(err.exit_code)
    except usage_errors as err:
        if type(err).__name__ == "NoArgsIsHelpError":  # `workbench` or a group alone: its help
            err.show(file=sys.stdout)  # type: ignore[attr-defined]  # help is output, as with --help
            sys.exit(0)
        print(_usage_line(err, sys.argv[1:]), file=sys.stderr)
        sys.exit(int(getattr(err, "exit_code", 2)) or 2)


if __name__ == "__main__":
    commands()
    main()
