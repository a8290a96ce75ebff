"""What every source kind shares: the unit of work (one video) and its cache fingerprint."""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

Progress = Callable[[int], None]
"""Called by a reader with the number of frames it has just finished (for the progress bar)."""


class SourceError(ValueError):
    """A SOURCE cannot be read; the message names the file or flag and the fix."""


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
        Image size override, px (None: from the data).
    frames_hint : int
        Expected number of frames, for the progress bar's total (0 when unknown).
    detector_factory : callable or None
        Video only: a picklable callable returning an object with ``.detect(image_bgr)``.
    """

    kind: str
    path: str
    name: str
    width: int | None = None
    height: int | None = None
    frames_hint: int = 0
    detector_factory: Any = None

    def fingerprint(self) -> str:
        """Identifies the input and the settings; a cache entry is reused only if it matches."""
        p = Path(self.path)
        files = sorted(p.rglob("*")) if p.is_dir() else [p]
        h = hashlib.sha256()
        h.update(f"{self.kind}|{self.name}|{self.width}|{self.height}".encode())
        for f in files:
            if f.is_file():
                st = f.stat()
                h.update(f"|{f.name}:{st.st_size}:{st.st_mtime_ns}".encode())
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
    """Both or neither of --width/--height, and positive."""
    if (width is None) != (height is None):
        raise SourceError("--width/--height: give both or neither")
    for name, value in (("width", width), ("height", height)):
        if value is not None and value <= 0:
            raise SourceError(f"--{name}: must be a positive number of pixels, got {value}")
