"""What every source kind shares: the unit of work (one video) and its cache fingerprint."""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from scopepilot.clinical.records import MAX_IMAGE_PX

Progress = Callable[[int], None]
"""Called by a reader with the number of frames it has just finished (for the progress bar)."""

READER_VERSION = "2"
"""Part of every cache key: bump it when a reading rule changes (what counts, what is excluded),
so that results cached under the old rule are recomputed instead of trusted."""
HASH_CONTENT_MAX_BYTES = 16 * 2**20
"""Files up to this size (labels, CSVs, models) are keyed by their content; larger ones (videos)
by size and modification time, since hashing gigabytes of video on every run would cost more
than the cache saves."""


class SourceError(ValueError):
    """A SOURCE cannot be read; the message names the file or flag and the fix."""


def file_identity(path: Path) -> str:
    """A string that changes whenever the file's content does (content hash, or size + mtime).

    An unreadable file gets a key that matches no cache entry; its reader then reports the error.
    """
    try:
        st = path.stat()
        if st.st_size <= HASH_CONTENT_MAX_BYTES:
            return f"sha256={hashlib.sha256(path.read_bytes()).hexdigest()}"
    except OSError as e:
        return f"unreadable:{e.errno}"
    return f"size={st.st_size},mtime_ns={st.st_mtime_ns}"


@dataclass(frozen=True)
class Unit:
    """One video (or label sequence) of a SOURCE: what one worker processes and one cache file holds.

    Attributes
    ----------
    kind : {"endovis", "yolo", "track", "video"}
        Which reader handles it.
    path : str
        The file (EndoVis JSON, track CSV, video) or folder (YOLO labels).
    name : str
        Unique name within the run (path relative to SOURCE).
    width, height : int or None
        Image size, px: the --width/--height override, or the size the source resolved
        when the unit was made (YOLO: from the images); None = read from the data.
    frames_hint : int
        Expected number of frames, for the progress bar's total (0 when unknown).
    detector_factory : callable or None
        Video only: a picklable callable returning an object with ``.detect(image_bgr)``.
    class_map : tuple of (int, str)
        YOLO only: class id → name, as resolved from ``classes.txt`` / ``data.yaml``.
    files : tuple of str
        The files the reader reads (empty: ``path`` itself); the cache key covers exactly these.
    """

    kind: str
    path: str
    name: str
    width: int | None = None
    height: int | None = None
    frames_hint: int = 0
    detector_factory: Any = None
    class_map: tuple[tuple[int, str], ...] = ()
    files: tuple[str, ...] = ()

    def fingerprint(self) -> str:
        """Every input that changes the unit's result; a cache entry is reused only if it matches.

        Covers the reading rules (:data:`READER_VERSION`), the image size and class names
        the result is computed with, the content of every file read, and for videos the
        detector (model file, thresholds) and the decoder's version.
        """
        h = hashlib.sha256()
        h.update(f"v{READER_VERSION}|{self.kind}|{self.name}|{self.width}|{self.height}|"
                 f"{list(self.class_map)}".encode())
        root = Path(self.path)
        for f in self.files or (self.path,):
            p = Path(f)
            rel = p.relative_to(root) if p != root and root in p.parents else p.name
            h.update(f"|{rel}:{file_identity(p)}".encode())
        if self.kind == "video":
            import cv2  # decoders of another OpenCV/FFmpeg build may yield other pixels
            h.update(f"|opencv:{cv2.__version__}".encode())
        if self.detector_factory is not None:
            key = getattr(self.detector_factory, "cache_key", None)
            h.update(f"|detector:{key() if callable(key) else repr(self.detector_factory)}".encode())
        return h.hexdigest()

    def cache_name(self) -> str:
        """File name of the cache entry: readable name plus a hash of the name (unique)."""
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", self.name)[-80:]
        return f"{safe}-{hashlib.sha1(self.name.encode()).hexdigest()[:10]}.npz"


def frame_number(stem: str, fallback: int) -> int:
    """The last run of digits in a file stem (``img_000123_raw`` → 123), else ``fallback``."""
    digits = re.findall(r"\d+", stem)
    return int(digits[-1]) if digits else fallback


def check_size(width: int | None, height: int | None) -> None:
    """Both or neither of --width/--height, each a whole number of pixels in 1..MAX_IMAGE_PX."""
    if (width is None) != (height is None):
        raise SourceError("--width/--height: give both or neither")
    for name, value in (("width", width), ("height", height)):
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_IMAGE_PX:
            raise SourceError(f"--{name}: must be a whole number of pixels from 1 to {MAX_IMAGE_PX}, "
                              f"got {value!r}; pass the image's real size")


def read_text(path: Path, what: str) -> str:
    """The UTF-8 text of ``path``; :class:`SourceError` naming the file for binary or unreadable files."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise SourceError(f"{what} {path}: not a text file (byte {e.start} is not UTF-8); "
                          "pass the label file itself, not an image or archive") from None
    except OSError as e:
        raise SourceError(f"{what} {path}: cannot be read ({e.strerror}); check the path and its "
                          "permissions") from None
