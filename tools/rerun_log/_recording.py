"""One recording stream writing one `.rrd` file, and what the loggers share: timeline, colours, frame encoding."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from airsim.infra.errors import InputError

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

APP_ID = "runway-workbench"
"""Prefix of every application id; each recording kind gets its own id (see ``recording``)."""

TIMELINE = "time"
"""The timeline every timed entity is logged on: seconds since the start of a rollout."""

DAY_TIMELINE = "sun_hour"
"""The timeline of a tube's day sweep: a duration since midnight, so the viewer shows each slice's time of day."""

FAILED_RGB = (214, 39, 40)
SAFE_RGB = (44, 160, 44)
UNSAFE_RGB = (214, 39, 40)


def rrd_path(out_path: str | Path) -> Path:
    """Check that ``out_path`` names an ``.rrd`` file and create its folder."""
    out = Path(out_path)
    if out.suffix != ".rrd":
        raise InputError(f"`out_path` must end in .rrd; got {str(out)!r}.")
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


@contextmanager
def recording(
    out_path: str | Path, kind: str, blueprint: rrb.Blueprint, name: str | None = None
) -> Iterator[rr.RecordingStream]:
    """A recording stream saving to ``out_path`` with ``blueprint`` as its default layout; finalised on exit.

    Each ``kind`` (trajectories, tubes, detector) has its own application id: the viewer keeps one
    active blueprint per application, so recordings of different kinds opened together would
    otherwise share one layout.
    """
    import rerun as rr

    out = rrd_path(out_path)
    rec = rr.RecordingStream(f"{APP_ID}-{kind}", recording_id=uuid.uuid4())
    rec.set_log_time_enabled(False)  # only the "time" timeline: files differ only by content
    rec.save(out, default_blueprint=blueprint)
    if name:
        rec.send_recording_name(name)
    try:
        yield rec
    finally:
        rec.flush()
        rec.disconnect()  # drops the file sink, which writes the footer (needed by RrdReader.store())


def entity_part(name: str) -> str:
    """``name`` escaped as one entity-path part (condition names may hold characters rerun reserves)."""
    import rerun as rr

    return str(rr.escape_entity_path_part(name))


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """An RGB uint8 image (H, W, 3) as JPEG bytes (OpenCV, a core dependency)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV fails only on malformed input
        raise InputError(f"`image` could not be JPEG-encoded; got shape {image.shape}.")
    return bytes(buf.tobytes())


def image_archetype(image: np.ndarray, jpeg_quality: int | None) -> rr.Image | rr.EncodedImage:
    """``rr.Image`` of an (H, W, 3) uint8 frame, or ``rr.EncodedImage`` (JPEG) when a quality is given."""
    import rerun as rr

    if jpeg_quality is None:
        return rr.Image(image)
    return rr.EncodedImage(contents=encode_jpeg(image, jpeg_quality), media_type="image/jpeg")


def check_jpeg_quality(jpeg_quality: int | None) -> None:
    """Validate the optional JPEG quality (1..100) of logged frames."""
    if jpeg_quality is not None and not 1 <= int(jpeg_quality) <= 100:
        raise InputError(f"`jpeg_quality` must be None or in 1..100; got {jpeg_quality}.")
