"""What a render needs from the machine: checked up front where it can be, said in one line where not.

- One unit's images are one chunk of the images' codec (blosc), which takes at most
  ``MAX_CHUNK_BYTES`` (2,147,483,631 bytes, numcodecs' ``blosc.MAX_BUFFERSIZE``); a config whose
  unit is larger is refused before anything is rendered or written (``check_chunk``).
- A full disk, a disk quota or a file-size limit (``ENOSPC``, ``EDQUOT``, ``EFBIG``) met while
  writing ends the run in one line naming the limit (``resource_error``); the units finished
  before it are kept, and the same command resumes once the limit is lifted.
"""

from __future__ import annotations

import errno
import resource
import shutil
from pathlib import Path

from numcodecs.blosc import MAX_BUFFERSIZE

from airsim.infra.errors import InputError, WorkbenchError

MAX_CHUNK_BYTES: int = MAX_BUFFERSIZE  # blosc's largest buffer: INT32_MAX - 16 = 2,147,483,631 bytes


class ResourceExhausted(WorkbenchError, OSError):
    """The disk is full, a quota is reached or a file would pass the file-size limit."""


def check_chunk(unit_size: int, width: int, height: int) -> None:
    """Refuse a unit whose images (``unit_size`` x height x width x 3 bytes) pass the codec's chunk limit."""
    frame = width * height * 3
    if unit_size * frame > MAX_CHUNK_BYTES:
        fits = MAX_CHUNK_BYTES // frame
        raise InputError(
            f"`unit_size` x the image size must fit one chunk of the images' codec (blosc takes at most "
            f"{MAX_CHUNK_BYTES:,} bytes); got {unit_size} x {width}x{height}x3 = {unit_size * frame:,} bytes: "
            f"use --unit-size {fits} or less, or a smaller --resolution."
        )


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"


def resource_error(err: BaseException, root: Path, kept: str) -> ResourceExhausted | None:
    """The one-line error for an ``OSError`` that is a full disk, a quota or the file-size limit; else None.

    ``kept`` says what of the run is kept (e.g. "3 of 10 units are done and kept").
    """
    if not isinstance(err, OSError) or isinstance(err, WorkbenchError):
        return None
    where = f" writing {err.filename}" if err.filename else ""
    if err.errno == errno.EFBIG:
        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        limit = "unlimited" if soft == resource.RLIM_INFINITY else _size(soft)
        what = f"a file passed the file-size limit (EFBIG{where}; `ulimit -f` allows {limit} a file)"
        fix = "raise the limit, or render smaller units (--unit-size)"
    elif err.errno in (errno.ENOSPC, errno.EDQUOT):
        try:
            free = _size(shutil.disk_usage(root).free)
        except OSError:
            free = "unknown"
        name = "ENOSPC" if err.errno == errno.ENOSPC else "EDQUOT"
        what = f"the disk holding {root} is full ({name}{where}; {free} free)"
        fix = "free space (or choose another --out)"
    else:
        return None
    return ResourceExhausted(f"{what}; {kept}; {fix}, then run the same command again to resume.")
