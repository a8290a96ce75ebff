"""Videos run through a tip detector: every frame is counted, each detection's box centre is a tip.

The detector comes from a *factory*: a picklable callable returning an object with
``.detect(image_bgr) -> list[Detection]`` (``Detection.u, .v`` box centre px,
``.class_name``). Each worker calls the factory once, so detectors are never pickled.
The default factory loads ``scopepilot.vision.load_detector`` lazily. A factory may
define ``cache_key()`` so that cached results are redone when the detector changes.
"""

from __future__ import annotations

from pathlib import Path

import cv2

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.sources.base import Progress, SourceError, Unit

VIDEO_EXTS = (".avi", ".mp4", ".mov", ".mkv", ".mpg", ".mpeg", ".m4v", ".wmv")
PROGRESS_EVERY = 10
"""Frames between progress reports (fewer messages between processes)."""


class DetectorUnavailable(SourceError):
    """The default detector cannot be loaded."""


class DefaultDetectorFactory:
    """Builds ``scopepilot.vision.load_detector(model_path)`` inside the worker.

    Parameters
    ----------
    model_path : str or None
        Detector model file; None for the package's default model.
    threads : int
        ONNX Runtime threads per worker. One by default: the engine already runs one
        worker per core, and more threads than cores slow every worker down.
    """

    def __init__(self, model_path: str | None = None, threads: int = 1) -> None:
        self.model_path = model_path
        self.threads = threads

    def cache_key(self) -> str:
        if self.model_path and Path(self.model_path).is_file():
            st = Path(self.model_path).stat()
            return f"default:{self.model_path}:{st.st_size}:{st.st_mtime_ns}"
        return f"default:{self.model_path}"

    def __call__(self):
        try:
            from scopepilot.vision import load_detector
        except ImportError as e:
            raise DetectorUnavailable(
                "video SOURCE needs the tip detector, but scopepilot.vision.load_detector "
                f"cannot be imported ({e}); install scopepilot with its vision package, or "
                "run `stats` on labels (EndoVis JSON, YOLO folder, track CSV) instead") from None
        return load_detector(model_path=self.model_path, threads=self.threads)

    def __repr__(self) -> str:
        return f"DefaultDetectorFactory({self.model_path!r}, threads={self.threads})"


def is_video(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in VIDEO_EXTS


def frame_count(path: Path) -> int:
    """Frame count from the container (0 when it does not say)."""
    cap = cv2.VideoCapture(str(path))
    try:
        return max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    finally:
        cap.release()


def discover(source: Path, detector_factory) -> list[Unit]:
    """One unit per video file (``source`` or every video below a folder)."""
    files = [source] if source.is_file() else sorted(p for p in source.rglob("*") if is_video(p))
    if not files:
        raise SourceError(f"SOURCE {source}: no video files ({', '.join(VIDEO_EXTS)}) found")
    root = source.parent if source.is_file() else source
    factory = detector_factory or DefaultDetectorFactory()
    return [Unit(kind="video", path=str(f), name=str(f.relative_to(root)),
                 frames_hint=frame_count(f), detector_factory=factory) for f in files]


def read(unit: Unit, progress: Progress) -> TipRecords:
    """Detect tips in every frame of one video."""
    detector = unit.detector_factory()
    cap = cv2.VideoCapture(unit.path)
    if not cap.isOpened():
        raise SourceError(f"video {unit.path}: cannot be opened by OpenCV; convert it (e.g. to MP4 "
                          "or MJPG AVI)")
    width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
    height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    classes: list[str] = []
    frames = []
    pending = 0
    try:
        index = 0
        while True:
            ok, image = cap.read()
            if not ok:
                break
            tips = []
            for det in detector.detect(image):
                name = str(det.class_name)
                if name not in classes:
                    classes.append(name)
                tips.append((float(det.u), float(det.v), classes.index(name)))
            frames.append((index, tips))
            index += 1
            pending += 1
            if pending >= PROGRESS_EVERY:
                progress(pending)
                pending = 0
    finally:
        cap.release()
        if pending:
            progress(pending)
    return TipRecords.from_frames(unit.name, width, height, classes, frames)
