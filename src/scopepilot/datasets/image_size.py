"""A frame's size (px) from its image file: the JPEG or PNG header, else a full decode.

Reading the header costs a few hundred bytes instead of decoding 2,000 frames; it is what
the annotation's stated size is checked against, so that a box normalised to the wrong
size (a resized copy of the frame, a swapped file) is refused rather than shifted.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

from scopepilot.datasets.records import DatasetError

#: JPEG start-of-frame markers (baseline, progressive, lossless …); C4, C8 and CC are other tables
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
#: markers without a length field
_STANDALONE = frozenset([0x01, 0xD8, *range(0xD0, 0xD8)])


def _jpeg_size(fh: BinaryIO) -> tuple[int, int] | None:
    """(width, height) (px) from a JPEG's start-of-frame segment, None when there is none."""
    if fh.read(2) != b"\xff\xd8":
        return None
    while True:
        byte = fh.read(1)
        while byte and byte != b"\xff":  # stray bytes before a marker
            byte = fh.read(1)
        while byte == b"\xff":  # fill bytes
            byte = fh.read(1)
        if not byte:
            return None
        marker = byte[0]
        if marker in _STANDALONE:
            continue
        length = fh.read(2)
        if len(length) < 2:
            return None
        if marker in _SOF:
            data = fh.read(5)  # precision, height, width
            if len(data) < 5:
                return None
            return int.from_bytes(data[3:5], "big"), int.from_bytes(data[1:3], "big")
        fh.seek(int.from_bytes(length, "big") - 2, 1)


def _png_size(fh: BinaryIO) -> tuple[int, int] | None:
    """(width, height) (px) from a PNG's IHDR chunk, None when the file is no PNG."""
    head = fh.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def image_size(path: Path) -> tuple[int, int]:
    """The (width, height) (px) of the image at ``path``.

    Raises
    ------
    DatasetError
        When the file is missing or is no image OpenCV can read.
    """
    try:
        with open(path, "rb") as fh:
            size = _jpeg_size(fh)
            if size is None:
                fh.seek(0)
                size = _png_size(fh)
    except OSError as err:
        raise DatasetError(f"{path}: cannot read the image ({err.strerror or err})") from None
    if size is not None and size[0] > 0 and size[1] > 0:
        return size
    import cv2  # other formats (BMP, TIFF, WebP), or a header this reader does not parse

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{path}: is not an image OpenCV can read")
    return int(img.shape[1]), int(img.shape[0])


def check_size(path: Path, width: int, height: int, annotation: Path) -> None:
    """Refuse a frame whose image file is not ``width`` × ``height`` (px), as its annotation states."""
    actual = image_size(path)
    if actual != (width, height):
        raise DatasetError(f"{path}: the image is {actual[0]}×{actual[1]} px but {annotation} says "
                           f"{width}×{height} px; its boxes would be normalised to the wrong size. "
                           "Fix the annotation or use the original image")
