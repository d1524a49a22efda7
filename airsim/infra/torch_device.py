"""Which torch device a training runs on: ``cpu`` (the default everywhere) or ``cuda[:i]`` where present."""

from __future__ import annotations

import re

import torch

from airsim.infra.errors import InputError

_NAME = re.compile(r"cpu|cuda(:\d+)?")


def check_device(device: str) -> str:
    """``device`` if it names a device kind we train on ('cpu', 'cuda', 'cuda:1'), else a one-line error."""
    if not _NAME.fullmatch(device):
        raise InputError(f"`device` must be 'cpu' or 'cuda[:i]'; got {device!r}.")
    return device


def resolve_device(device: str) -> torch.device:
    """The torch device of ``device``; 'cuda' without a CUDA device is an error, not a silent CPU run."""
    check_device(device)
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(
            f"`device` must name a present device; got {device!r} but no CUDA device is available."
        )
    return torch.device(device)
