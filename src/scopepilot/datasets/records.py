"""A labelled frame as every reader returns it: the image, its own size and its boxes in pixels.

Coordinates are pixel edges (px): x to the right, y down, the image spans ``[0, width] ×
[0, height]``; a box is its corners ``(x0, y0, x1, y1)``. Each reader converts its format
to this, so clipping, class mapping and the YOLO writer see one representation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path


class DatasetError(ValueError):
    """A source that cannot be imported; the message is one line naming the file and the fix."""


@dataclass(frozen=True)
class Box:
    """One labelled box: the source's class name and its corners (px)."""

    cls: str
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def area(self) -> float:
        """Area (px²); 0 for a box of no width or no height."""
        return max(self.x1 - self.x0, 0.0) * max(self.y1 - self.y0, 0.0)


@dataclass(frozen=True)
class Frame:
    """One image with its labels.

    Attributes
    ----------
    image : Path
        The image file (read, never written).
    width, height : int
        The frame's own size (px), as its annotation states and its file confirms.
    boxes : tuple of Box
        The labelled boxes (px), in the source's class names.
    annotation : Path
        The file the boxes came from; errors name it.
    split : str or None
        The split the source put the frame in (YOLO ``images/train`` …), None when it has none.
    group : str
        The group key (the video), set by :mod:`~scopepilot.datasets.split`.
    """

    image: Path
    width: int
    height: int
    boxes: tuple[Box, ...]
    annotation: Path
    split: str | None = None
    group: str = field(default="")

    @property
    def name(self) -> str:
        """The output file stem (the source image's)."""
        return self.image.stem

    def with_group(self, group: str) -> "Frame":
        """The same frame with its group key."""
        return replace(self, group=group)


def make_box(cls: str, x0: float, y0: float, x1: float, y1: float, where: str) -> Box:
    """A :class:`Box` from corners (px), refusing NaN, infinity and inverted corners.

    A NaN or a swapped corner means a corrupt annotation; guessing what was meant would
    move a label silently, so it is an error naming ``where`` (file and object). A box of
    zero width or height is accepted here and dropped, counted, by
    :func:`~scopepilot.datasets.boxes.clip_box`.
    """
    coords = (x0, y0, x1, y1)
    if not all(math.isfinite(c) for c in coords):
        raise DatasetError(f"{where}: box {cls!r} has a non-finite coordinate {list(coords)}; fix the annotation")
    if x1 < x0 or y1 < y0:
        raise DatasetError(f"{where}: box {cls!r} has its corners swapped (x0, y0, x1, y1 = {list(coords)}); "
                           "fix the annotation")
    return Box(cls, float(x0), float(y0), float(x1), float(y1))


def parse_number(text: str | None, what: str, where: str) -> float:
    """``text`` as a float, or a :class:`DatasetError` naming ``what`` and ``where``."""
    if text is None:
        raise DatasetError(f"{where}: {what} is missing")
    try:
        return float(str(text).strip())
    except (TypeError, ValueError):
        raise DatasetError(f"{where}: {what} is not a number ({text!r})") from None


def frame_size(value_w, value_h, where: str) -> tuple[int, int]:
    """An annotation's stated frame size (px) as two positive integers, or a :class:`DatasetError`."""
    w, h = parse_number(value_w, "width", where), parse_number(value_h, "height", where)
    if not (w.is_integer() and h.is_integer() and w > 0 and h > 0):
        raise DatasetError(f"{where}: frame size {value_w}×{value_h} is not two positive whole numbers of px")
    return int(w), int(h)


#: image suffixes the readers look for (what Ultralytics trains from)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass
class Source:
    """What a reader found: the frames, and counts of what it skipped or assumed (reported)."""

    frames: list[Frame]
    notes: dict[str, int] = field(default_factory=dict)
