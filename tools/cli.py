"""The `workbench` command: thin typer wrappers that parse arguments and call plain functions.

User mistakes (unknown names, bad values, bad files) end in one line on stderr and exit code 2;
a traceback means a bug.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(
    add_completion=False, no_args_is_help=True, help="Runway workbench: safety of vision-based controllers."
)
console = Console()


class UserError(Exception):
    """A mistake in the command line or an input file: reported in one line."""


def _user_errors() -> tuple[type[BaseException], ...]:
    from pydantic import ValidationError

    from airsim.environment import ConditionError
    from airsim.gl import GLBackendError
    from airsim.runway_specs import RunwayError

    return (
        UserError,
        RunwayError,
        ConditionError,
        GLBackendError,
        ValidationError,
        ValueError,
        FileNotFoundError,
    )


@app.command()
def scenes() -> None:
    """List the registered runways and conditions."""
    import airsim
    from airsim.environment import PRESETS

    t = Table(title="runways (assets/runways/*.toml)")
    for col in ("name", "B [m]", "X [m]", "length [m]", "pavement", "description"):
        t.add_column(col)
    for name in airsim.runways():
        r = airsim.runway(name)
        t.add_row(
            name,
            f"{r.half_width_m:g}",
            f"{r.domain_half_width_m:g}",
            f"{r.length_m:g}",
            r.pavement.kind,
            r.description,
        )
    console.print(t)
    c = Table(title="conditions (<time>-<cloud>, or hour=H,cloud=C)")
    for col in ("name", "sun hour", "cloud cover"):
        c.add_column(col)
    for name, p in PRESETS.items():
        c.add_row(name, f"{p.sun_hour:g}", f"{p.cloud_cover:g}")
    console.print(c)


@app.command()
def render(
    preview: str = typer.Option(
        None, "--preview", help="write a preview sheet of this runway (all conditions, a few states)"
    ),
    out: Path = typer.Option(Path("runs/preview"), "--out", help="output folder"),
    resolution: str = typer.Option("360x200", "--resolution", help="image size WxH"),
) -> None:
    """Render images: `--preview RUNWAY` writes one labelled PNG sheet of the six conditions."""
    from airsim.camera import parse_resolution
    from airsim.runway_specs import runway

    size = parse_resolution(resolution)
    if preview is None:
        raise UserError("render needs --preview RUNWAY (dataset rendering arrives with the datasets issue).")
    spec = runway(preview)
    from tools.preview import preview_sheet

    path = preview_sheet(
        spec.name if not preview.endswith(".toml") else preview, Path(out) / f"{spec.name}.png", size
    )
    console.print(f"preview sheet: {path}")


@app.command()
def demo(out: Path = typer.Option(Path("runs/preview"), "--out", help="output folder")) -> None:
    """The README's main job until the study runner lands: a preview sheet for every runway."""
    import airsim
    from tools.preview import preview_sheet

    for name in airsim.runways():
        path = preview_sheet(name, Path(out) / f"{name}.png")
        console.print(f"{name}: {path}")


def validation_line(err: BaseException) -> str:
    """One line from a pydantic ValidationError: the field, the rule and the value."""
    e = err.errors()[0]  # type: ignore[attr-defined]
    text = str(e["msg"]).removeprefix("Value error, ")
    if "got" in text:
        return text
    return f"`{'.'.join(str(p) for p in e['loc'])}` {text}; got {e.get('input')!r}."


def main() -> None:
    """Entry point: run the app, turning user mistakes into one line and exit code 2."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        user_errors = _user_errors()  # imports airsim, which picks the GL backend
    except Exception as err:
        if type(err).__name__ != "GLBackendError":
            raise
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    try:
        app(standalone_mode=False)
    except user_errors as err:
        msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if type(err).__name__ == "ValidationError":
            msg = validation_line(err)
        print(f"error: {msg}", file=sys.stderr)
        sys.exit(2)
    except typer.Abort:
        sys.exit(130)
    except SystemExit:
        raise
    except Exception as err:  # click usage errors come through as ClickException
        import click

        if isinstance(err, click.ClickException):
            err.show()
            sys.exit(err.exit_code)
        raise


if __name__ == "__main__":
    main()
