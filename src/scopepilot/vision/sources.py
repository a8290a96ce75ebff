"""Frame sources for ``scopepilot track``: a video file, a folder of images or a camera index.

Each source yields ``(index, time_s, frame_or_None, note)``; a frame that cannot be read
is yielded as ``None`` with a note, so that the caller records it instead of stopping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"}


class SourceError(RuntimeError):
    """The input cannot be opened at all (missing, unreadable, empty folder)."""


@dataclass
class FrameSource:
    """An opened input.

    Attributes
    ----------
    description : str
        What was opened (for messages).
    fps : float
        Frame rate used for ``time_s`` (from the video, else the ``fps`` argument).
    n_frames : int or None
        Number of frames when known (progress bar).
    """

    description: str
    fps: float
    n_frames: int | None
    _iter: Iterator[tuple[int, float, np.ndarray | None, str]]
    _release: object = None

    def __iter__(self) -> Iterator[tuple[int, float, np.ndarray | None, str]]:
        return self._iter

    def close(self) -> None:
        if self._release is not None:
            self._release.release()


def _video_frames(cap: cv2.VideoCapture, fps: float, n: int | None, max_frames: int | None):
    i = 0
    while max_frames is None or i < max_frames:
        ok, frame = cap.read()
        if not ok:
            if n is not None and i < n:
                # the container promised more frames: a corrupt/truncated stream. Record it and stop
                yield i, i / fps, None, f"read failed at frame {i} of {n} (corrupt or truncated video)"
            return
        yield i, i / fps, frame, ""
        i += 1


def _finite_fps(value: float) -> bool:
    """``value`` is a usable frame rate (frames/s): finite and > 0 (OpenCV reports 0 or NaN when unknown)."""
    return bool(value) and math.isfinite(value) and value > 0


def folder_images(folder: Path) -> list[Path]:
    """The images of ``folder`` that a folder source reads, in the order it reads them (by name)."""
    return sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def input_files(spec: str) -> list[Path]:
    """The files ``open_source(spec)`` would read: the video, or the folder's images (none for a camera).

    ``scopepilot track`` refuses an output that is one of them, so that ``--out`` or
    ``--csv`` can never overwrite what is being read.
    """
    if spec.isdigit():
        return []
    path = Path(spec)
    return folder_images(path) if path.is_dir() else [path]


def _folder_frames(files: list[Path], fps: float, max_frames: int | None):
    for i, f in enumerate(files[:max_frames] if max_frames else files):
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        yield i, i / fps, img, "" if img is not None else f"unreadable image '{f.name}'"


def open_source(spec: str, fps: float = 30.0, max_frames: int | None = None) -> FrameSource:
    """Open ``spec``: a camera index (``"0"``), a folder of images or a video file.

    Raises
    ------
    SourceError
        With the path and a hint, when nothing can be read from ``spec``.
    """
    if not _finite_fps(fps):
        raise ValueError(f"fps must be a finite number of frames/s > 0, got {fps}")
    if spec.isdigit():
        cap = cv2.VideoCapture(int(spec))
        if not cap.isOpened():
            raise SourceError(f"camera {spec} could not be opened (is a camera connected and free?)")
        cam_fps = cap.get(cv2.CAP_PROP_FPS)
        cam_fps = cam_fps if _finite_fps(cam_fps) else fps
        return FrameSource(f"camera {spec}", cam_fps, max_frames, _video_frames(cap, cam_fps, None, max_frames), cap)
    path = Path(spec)
    if path.is_dir():
        files = folder_images(path)
        if not files:
            raise SourceError(f"folder '{path}' holds no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
        n = len(files) if max_frames is None else min(len(files), max_frames)
        return FrameSource(f"folder {path} ({len(files)} images)", fps, n, _folder_frames(files, fps, max_frames))
    if not path.exists():
        raise SourceError(f"input '{spec}' not found: give a video file, a folder of images or a camera index")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise SourceError(f"video '{path}' could not be opened (unreadable file or unsupported codec)")
    vfps = cap.get(cv2.CAP_PROP_FPS)
    vfps = vfps if _finite_fps(vfps) else fps
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    n = count if count > 0 else None
    if n is not None and max_frames is not None:
        n = min(n, max_frames)
    return FrameSource(f"video {path}", vfps, n, _video_frames(cap, vfps, n, max_frames), cap)
