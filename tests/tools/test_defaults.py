"""Every shared default has one home (``airsim.infra.defaults``): each command's option and each stage config's field agrees."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import typer
from pydantic import BaseModel

import airsim
from airsim.infra import defaults
from tools.cli.app import commands
from tools.stages import STAGES

# option or field name -> the shared default (a config's value, then the command line's text)
SHARED: dict[str, tuple[Any, Any]] = {
    "resolution": (defaults.RESOLUTION, defaults.RESOLUTION_TEXT),
    "runway": (defaults.RUNWAY, defaults.RUNWAY),
    "runways": ((defaults.RUNWAY,), defaults.RUNWAY),
    "workers": (defaults.WORKERS, defaults.WORKERS),
    "conditions": (defaults.CONDITIONS, defaults.CONDITIONS_TEXT),
}
# the places whose default is another on purpose: (where, name) -> (its value, why)
OWN: dict[tuple[str, str], tuple[Any, str]] = {
    ("workbench rollout", "workers"): (
        0,
        "one trajectory set in this process (airsim.loop.jobs.run_many)",
    ),
    ("workbench tube verify", "workers"): (0, "a saved controller's check in this process"),
    ("workbench render", "runway"): (None, "required unless a --config names the runways"),
    ("workbench render", "conditions"): ("all", "every condition"),
    ("workbench policy sample", "conditions"): ("all", "every condition"),
    ("workbench controller train", "conditions"): (None, "the controller recipe's conditions"),
    ("render", "conditions"): (("morning-clear",), "a dataset's: one condition unless asked"),
    ("preview", "runways"): (("KMWH", "KATL", "PAEI", "KEWR", "KSFO"), "the paper's five, in its order"),
    ("explain", "runway"): (None, "the tube's runway"),
}


def _commands(cmd: Any, path: tuple[str, ...] = ("workbench",)) -> Iterator[tuple[str, Any]]:
    subs = getattr(cmd, "commands", None)
    if subs:
        for name, sub in subs.items():
            if not getattr(sub, "hidden", False):  # a deprecated alias is its new name's commands again
                yield from _commands(sub, (*path, name))
    else:
        yield " ".join(path), cmd


def _fields(model: type[BaseModel], where: str) -> Iterator[tuple[str, str, Any]]:
    """(where, field, default) of every field of ``model`` and of the configs it nests."""
    for name, f in model.model_fields.items():
        if isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel):
            yield from _fields(f.annotation, f"{where}.{name}")
        elif f.is_required():
            continue
        else:
            yield where, name, f.get_default(call_default_factory=True)


def _check(where: str, name: str, value: Any, shared: Any) -> str | None:
    """What is wrong with ``where``'s default of ``name`` (None: nothing)."""
    if (where, name) in OWN:
        own, why = OWN[(where, name)]
        return None if value == own else f"{where} {name}: {value!r}, not its own {own!r} ({why})"
    return None if value == shared else f"{where} {name}: {value!r}, not the shared {shared!r}"


def test_every_commands_shared_options_default_to_the_one_home() -> None:
    wrong, seen = [], set()
    for where, cmd in _commands(typer.main.get_command(commands())):
        for p in cmd.params:
            if p.name in SHARED:
                value = p.default() if callable(p.default) else p.default
                seen.add(p.name)
                wrong.append(_check(where, p.name, value, SHARED[p.name][1]))
    assert [w for w in wrong if w] == []
    assert seen == {"resolution", "runway", "workers", "conditions"}  # the walk reaches them


def test_every_stage_configs_shared_fields_default_to_the_one_home() -> None:
    wrong, seen = [], set()
    for st in STAGES:
        for where, name, value in _fields(st.config, st.name):
            if name in SHARED:
                seen.add(name)
                wrong.append(_check(where, name, value, SHARED[name][0]))
    assert [w for w in wrong if w] == []
    assert seen == set(SHARED)


def test_the_command_lines_text_is_the_configs_value() -> None:
    from airsim.camera.config import parse_resolution

    assert parse_resolution(defaults.RESOLUTION_TEXT) == defaults.RESOLUTION
    assert tuple(defaults.CONDITIONS_TEXT.split(",")) == defaults.CONDITIONS
    assert set(defaults.CONDITIONS) <= set(airsim.conditions()) and defaults.RUNWAY in airsim.runways()
