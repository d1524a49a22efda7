"""One writer per dataset: an OS lock on ``DIR/writer.lock``, and the store's identity, re-checked.

The lock is ``fcntl.flock`` on a file in the store, held for as long as a render (or a repair)
runs: the kernel drops it when its holder ends, however it ends, so a killed writer never leaves
a stale lock. A second writer is refused at once, before it writes anything.

The identity is a random ``store_id`` the manifest gets when the store is created. A writer reads
it when it starts and again before each unit and when it ends: a store deleted or replaced under
it (by a process that did not take the lock) is then said, not reported as rendered.
"""

from __future__ import annotations

import fcntl
import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from airsim.infra.errors import InputError, WorkbenchError

LOCK = "writer.lock"


class StoreBusy(InputError):
    """Another process holds the dataset's writer lock."""


class StoreReplaced(WorkbenchError):
    """The dataset a writer was writing was deleted or replaced by another process while it ran."""


def new_store_id() -> str:
    """A fresh identity for a store being created (128 random bits, hex)."""
    return uuid.uuid4().hex


@contextmanager
def writer_lock(root: Path, option: str = "--out") -> Iterator[None]:
    """Hold the single-writer lock of the dataset folder ``root`` (which must exist) for the block.

    Raises ``StoreBusy`` naming the folder when another process holds it. The file locked is
    checked to still be the one at ``DIR/writer.lock`` (a folder deleted and made again between
    the open and the lock would otherwise leave two writers, each holding a lock on another file).
    """
    path = Path(root) / LOCK
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except PermissionError:  # a lock file made read-only: flock needs no write access
            fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreBusy(
                f"`{option}` {root} is being written by another process (a `workbench render` or "
                f"`dataset check --repair` holds {path}); wait for it to end, or choose another {option}."
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the lock file was replaced between the open and the lock: take the new one
    try:
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def replaced(found: str | None, expected: str, root: Path) -> StoreReplaced | None:
    """The error to raise when the store's identity ``found`` is not the ``expected`` one; else None."""
    if found == expected:
        return None
    return StoreReplaced(
        f"{root} was deleted or replaced by another process while this render ran (its store id is "
        f"now {found or 'gone'}, not {expected or 'none'}); nothing more was written into it and this "
        f"run's units are not in it: see `workbench dataset check {root}`, then render again."
    )


def check_same(found: str | None, expected: str, root: Path) -> None:
    """Raise ``StoreReplaced`` unless the store's identity ``found`` is the ``expected`` one."""
    err = replaced(found, expected, root)
    if err is not None:
        raise err
