"""Videos run through a tip detector: every frame is counted, each detection's box centre is a tip.

The detector comes from a *factory*: a picklable callable returning an object with
``.detect(image_bgr) -> list[Detection]`` (``Detection.u, .v`` box centre px,
``.class_name``). Each worker calls the factory once, so detectors are never pickled.
The default factory loads ``scopepilot.vision.load_detector`` lazily, on the detector
trained on real frames (``scopepilot.vision.REAL_MODEL``: recordings are real video), or the
render-trained one with a warning while that file is not installed. A factory may
define ``cache_key()`` so that cached results are redone when the detector changes.

A video whose container declares more frames than can be decoded (truncated or corrupt,
the rule ``scopepilot track`` applies) gives the frames decoded, marked partial
(:attr:`TipRecords.partial`): ``stats`` reports it and the cache keeps the mark.
"""

from __future__ import annotations

from pathlib import Path

import cv2

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.sources.base import Progress, SourceError, Unit, file_identity

VIDEO_EXTS = (".avi", ".mp4", ".mov", ".mkv", ".mpg", ".mpeg", ".m4v", ".wmv")
PROGRESS_EVERY = 10
"""Frames between progress reports (fewer messages between processes)."""


class DetectorUnavailable(SourceError):
    """The default detector cannot be loaded."""


class DefaultDetectorFactory:
    """Builds ``scopepilot.vision.load_detector(model_path, conf, iou, agnostic)`` inside the worker.

    Parameters
    ----------
    model_path : str or None
        Detector model file; None for the default of real video
        (:func:`scopepilot.vision.model_names.resolve_model`: the real-trained model, the
        render-trained one while it is not installed).
    threads : int
        ONNX Runtime threads per worker. One by default: the engine already runs one
        worker per core, and more threads than cores slow every worker down. Not part
        of the cache key: it changes the speed, not the detections.
    conf : float
        Confidence threshold (``load_detector``'s default).
    iou : float, optional
        NMS IoU threshold; ``None``, the default, is the one the model file carries
        (``load_detector``'s default).
    agnostic : bool
        Class-agnostic NMS (``load_detector``'s default).
    """

    def __init__(self, model_path: str | None = None, threads: int = 1, conf: float = 0.25,
                 iou: float | None = None, agnostic: bool = True) -> None:
        self.model_path = model_path
        self.threads = threads
        self.conf, self.iou, self.agnostic = conf, iou, agnostic
        self._key: str | None = None

    def cache_key(self) -> str:
        """The model file's content and every setting that changes the detections."""
        if self._key is None:  # hashing the model once per run, not once per video
            self._key = (f"model={self._model_identity()}|conf={self.conf}|iou={self.iou}|"
                         f"agnostic={self.agnostic}|onnxruntime={_onnxruntime_version()}")
        return self._key

    def _model_identity(self) -> str:
        path = self.model_path
        if path is None:
            try:  # the file the default resolves to: installing the real-trained model redoes the cache
                from scopepilot.vision.model_names import default_model_path

                path = default_model_path("real")
            except ImportError:  # no vision package (the module may be imported, the package not)
                return "default:unavailable"
        p = Path(path)
        return f"{p.name}:{file_identity(p)}" if p.is_file() else f"missing:{p}"

    def fallback(self) -> str | None:
        """Why the default detector is not the real-trained one (one line), ``None`` when it is or a file was given."""
        if self.model_path is not None:
            return None
        try:
            from scopepilot.vision.model_names import resolve_model

            return resolve_model(None, "real").fallback
        except ImportError:  # no vision package: read_unit says so, once per video
            return None

    def __call__(self):
        try:
            from scopepilot.vision import load_detector
        except ImportError as e:
            raise DetectorUnavailable(
                "video SOURCE needs the tip detector, but scopepilot.vision.load_detector "
                f"cannot be imported ({e}); install scopepilot with its vision package, or "
                "run `stats` on labels (EndoVis JSON, YOLO folder, track CSV) instead") from None
        from scopepilot.vision.model_names import default_model_path

        # load_detector's own default is the simulator's (rendered); a video is real footage
        path = self.model_path if self.model_path is not None else default_model_path("real")
        return load_detector(model_path=path, conf=self.conf, iou=self.iou,
                             threads=self.threads, agnostic=self.agnostic)

    def __repr__(self) -> str:
        return (f"DefaultDetectorFactory({self.model_path!r}, threads={self.threads}, conf={self.conf}, "
                f"iou={self.iou}, agnostic={self.agnostic})")


def _onnxruntime_version() -> str:
    try:
        import onnxruntime
    except ImportError:
        return "none"
    return onnxruntime.__version__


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
    _warn_fallback(factory)
    return [Unit(kind="video", path=str(f), name=str(f.relative_to(root)),
                 frames_hint=frame_count(f), detector_factory=factory) for f in files]


def _warn_fallback(factory) -> None:
    """Say once, in the process that finds the videos, when they run on the render-trained fallback."""
    note = factory.fallback() if isinstance(factory, DefaultDetectorFactory) else None
    if note is not None:
        from scopepilot.vision.model_names import warn_once

        warn_once(note)


def read(unit: Unit, progress: Progress) -> TipRecords:
    """Detect tips in every frame of one video; a truncated video is marked partial."""
    detector = unit.detector_factory()
    cap = cv2.VideoCapture(unit.path)
    if not cap.isOpened():
        raise SourceError(f"video {unit.path}: cannot be opened by OpenCV; convert it (e.g. to MP4 "
                          "or MJPG AVI)")
    declared = max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    classes: list[str] = []
    frames = []
    pending = 0
    try:
        while True:
            ok, image = cap.read()
            if not ok:
                break
            size = (image.shape[1], image.shape[0])  # the decoded frame, not the header, is the truth
            frames.append((len(frames), _tips(detector, image, classes)))
            pending += 1
            if pending >= PROGRESS_EVERY:
                progress(pending)
                pending = 0
    finally:
        cap.release()
        if pending:
            progress(pending)
    return TipRecords.from_frames(unit.name, *size, classes, frames,
                                  partial=truncation(len(frames), declared))


def _tips(detector, image, classes: list[str]) -> list[tuple[float, float, int]]:
    """The detections of one frame as ``(u, v, class_index)``, growing ``classes`` as names appear."""
    tips = []
    for det in detector.detect(image):
        name = str(det.class_name)
        if name not in classes:
            classes.append(name)
        tips.append((float(det.u), float(det.v), classes.index(name)))
    return tips


def truncation(decoded: int, declared: int) -> str:
    """Why a video with ``decoded`` of ``declared`` frames is partial ('' when it is complete)."""
    if declared and decoded < declared:
        return (f"truncated or corrupt: decoded {decoded} of the {declared} frames its container "
                f"declares; the other {declared - decoded} are not counted")
    return ""
