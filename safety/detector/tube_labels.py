"""Which tube labels which row: the tubes by runway, whether a tube answers at a split's condition, the labels.

A row's label is ``V <= 0`` of the tube of its own runway at its own condition. A tube trained on presets
answers at those only; a tube over the continuum of conditions answers at any ``hour=H,cloud=C`` inside its
box, so a detector's frames can be labelled at hours no policy sample was drawn at.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from airsim.datasets import Dataset
from airsim.infra.errors import InputError
from reachability.tube import Tube


def load_tubes(paths: Sequence[str | Path]) -> dict[str, tuple[Tube, Path]]:
    """Tubes by runway; two tubes of one runway are an error."""
    out: dict[str, tuple[Tube, Path]] = {}
    for p in paths:
        t = Tube.load(p)
        r = t.domain.runway
        if r in out:
            raise InputError(f"`tubes` must hold one tube per runway; {out[r][1]} and {p} are both {r}.")
        out[r] = (t, Path(p))
    return out


def check_answers(tube: Tube, split: str, runway: str, condition: str) -> None:
    """A one-line error unless ``tube`` answers at ``condition``: one of its conditions, or (a tube over the
    continuum of conditions) any point ``hour=H,cloud=C`` inside its box, so labels come at unsampled hours."""
    if condition in tube.conditions:
        return
    if tube.continuous:
        try:
            tube.check_condition(condition)
            return
        except InputError as err:
            raise InputError(f"split `{split}` needs condition {condition!r} on {runway}: {err}") from None
    raise InputError(
        f"split `{split}` needs condition {condition!r} on {runway}; its tube has {', '.join(tube.conditions)}."
    )


def label_rows(ds: Dataset, tubes: Mapping[str, tuple[Tube, Path]]) -> tuple[np.ndarray, np.ndarray]:
    """Tube values ``V`` (N,) and labels ``V <= 0`` (N,) int8 of every row of an image dataset."""
    values = np.empty(len(ds), np.float32)
    for ri, r in enumerate(ds.runways):
        tube = tubes[r][0]
        for ci, c in enumerate(ds.conditions):
            sel = np.flatnonzero((ds.runway_index == ri) & (ds.condition_index == ci))
            if len(sel):
                values[sel] = tube.value(ds.state[sel].astype(np.float64), c)
    return values, (values <= 0).astype(np.int8)
