"""One-line messages for user mistakes caught by pydantic: the field, the rule and the value."""

from __future__ import annotations

from pydantic import ValidationError


def one_line(err: ValidationError) -> str:
    """'`field` rule; got value.' from the first error of a ValidationError."""
    e = err.errors()[0]
    text = str(e["msg"]).removeprefix("Value error, ")
    if "got" in text:
        return text.rstrip(".") + "."
    where = ".".join(str(p) for p in e["loc"]) or "(value)"
    return f"`{where}` {text}; got {e.get('input')!r}."
