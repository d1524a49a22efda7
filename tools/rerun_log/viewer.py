"""Open runs in the rerun viewer: turn a saved run into an `.rrd`, and spawn the viewer where a display exists."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from airsim.infra.errors import MissingInput
from airsim.infra.outputs import claim_file

TRAJECTORIES_RRD = "trajectories.rrd"
"""File name of the recording written beside saved trajectories when no ``out`` is given."""


def has_display() -> bool:
    """True where a viewer window can open: macOS, Windows, or a set ``DISPLAY``/``WAYLAND_DISPLAY``."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_command(rrd: str | Path) -> list[str]:
    """The command that opens ``rrd`` in the rerun viewer (the ``rerun`` executable of rerun-sdk)."""
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(exe).exists():
        return [sys.executable, "-m", "rerun", str(rrd)]
    return [exe, str(rrd)]


def recording_of(
    path_or_dir: str | Path, out: str | Path | None = None, jpeg_quality: int | None = 90
) -> Path:
    """The ``.rrd`` for ``path_or_dir``: the file itself (copied to ``out`` if given), or one written from it.

    A folder written by ``Trajectories.save`` becomes ``out`` (default ``<folder>/trajectories.rrd``),
    its frames stored as JPEG at ``jpeg_quality`` (None keeps them lossless).
    """
    p = Path(path_or_dir)
    if p.is_file() and p.suffix == ".rrd":
        if out is None or Path(out).resolve() == p.resolve():
            return p
        dest = Path(out)
        claim_file(dest, overwrite=True, option="out", suffixes=(".rrd",))  # the caller claimed a user's name
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(p, dest)
        return dest
    if p.is_dir() and (p / "manifest.json").is_file():
        from airsim.loop.rollout import Trajectories
        from tools.rerun_log.trajectories import log_trajectories

        traj = Trajectories.load(p)
        return log_trajectories(traj, None, out or p / TRAJECTORIES_RRD, jpeg_quality=jpeg_quality)
    raise MissingInput(
        f"`path_or_dir` must be an .rrd file or a folder written by Trajectories.save (with manifest.json); got {str(p)!r}."
    )


def view(path_or_dir: str | Path, out: str | Path | None = None, spawn: bool = False) -> Path:
    """Write (or find) the ``.rrd`` of ``path_or_dir`` and return it; open the viewer if ``spawn`` and a display exists.

    Frames of saved trajectories are stored as JPEG (quality 90) to keep the file small. Without a
    display, or with ``spawn=False``, prints the command that opens the recording instead.
    """
    rrd = recording_of(path_or_dir, out)
    cmd = viewer_command(rrd)
    if spawn and has_display():
        subprocess.Popen(cmd, start_new_session=True)  # detached: the viewer outlives this process
        print(f"opened {rrd} in the rerun viewer")
    else:
        why = "no display (DISPLAY/WAYLAND_DISPLAY unset); " if spawn else ""
        print(f"{why}open the recording with: {' '.join(cmd)}")
    return rrd
