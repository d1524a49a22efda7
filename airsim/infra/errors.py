"""The project's error types for user mistakes, and one-line messages for pydantic's.

Every validator of the project raises one of these, so the command line can report a user
mistake in one line and still show the traceback of anything else (a real bug):

- ``WorkbenchError``: the base; the CLI prints its first line and exits with code 2.
- ``InputError``: a bad value, name or file (also a ``ValueError``, so ``except ValueError`` holds).
- ``MissingInput``: a file or folder that should exist does not (also a ``FileNotFoundError``).
- ``MissingExtra``: an optional dependency is not installed (also an ``ImportError``).
"""

from __future__ import annotations

from pydantic import ValidationError


class WorkbenchError(Exception):
    """A user mistake or an input the workbench refuses: reported in one line."""


class InputError(WorkbenchError, ValueError):
    """A bad value, name, option or file content."""


class MissingInput(InputError, FileNotFoundError):
    """A file or folder that must exist is missing."""


class MissingExtra(WorkbenchError, ImportError):
    """An optional dependency (an extra of the package) is not installed; the message names the pip command."""


def one_line(err: ValidationError) -> str:
    """'`field` rule; got value.' from the first error of a ValidationError."""
    e = err.errors()[0]
    text = str(e["msg"]).removeprefix("Value error, ")
    if "got" in text or e["type"] == "value_error":  # the project's validators name the value themselves
        return text.rstrip(".") + "."
    where = ".".join(str(p) for p in e["loc"]) or "(value)"
    return f"`{where}` {text}; got {e.get('input')!r}."
