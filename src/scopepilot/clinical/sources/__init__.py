"""SOURCE kinds of ``scopepilot stats``: one module each, all producing :class:`Unit` s and
:class:`~scopepilot.clinical.records.TipRecords`.

- ``endovis``: EndoVis'15 pose label JSON (file or folder)
- ``yolo``: folder(s) of YOLO ``.txt`` labels
- ``track``: CSV(s) written by ``scopepilot track``
- ``video``: video file(s), run through a detector
"""

from __future__ import annotations

from pathlib import Path

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.sources import endovis, track_csv, video, yolo
from scopepilot.clinical.sources.base import Progress, SourceError, Unit, check_size
from scopepilot.clinical.sources.video import DefaultDetectorFactory, DetectorUnavailable

KINDS = ("auto", "endovis", "yolo", "track", "video")
READERS = {"endovis": endovis.read, "yolo": yolo.read, "track": track_csv.read, "video": video.read}

__all__ = ["KINDS", "DefaultDetectorFactory", "DetectorUnavailable", "SourceError", "Unit",
           "detect_kind", "discover", "read_unit"]


def detect_kind(source: Path) -> str:
    """Guess the SOURCE kind from file names: .json, .csv, video extensions, .txt labels."""
    if source.is_file():
        suffix = source.suffix.lower()
        if suffix == ".json":
            return "endovis"
        if suffix == ".csv":
            return "track"
        if suffix in video.VIDEO_EXTS:
            return "video"
        raise SourceError(f"SOURCE {source}: cannot tell its kind from the extension {suffix!r}; "
                          f"pass --kind with one of {', '.join(KINDS[1:])}")
    found = {k: any(True for _ in source.rglob(pat)) for k, pat in
             (("endovis", "*.json"), ("track", "*.csv"), ("yolo", "*.txt"))}
    found["video"] = any(video.is_video(p) for p in source.rglob("*"))
    kinds = [k for k, v in found.items() if v]
    if len(kinds) == 1:
        return kinds[0]
    if not kinds:
        raise SourceError(f"SOURCE {source}: no label files (.json, .txt, .csv) or videos found")
    raise SourceError(f"SOURCE {source}: holds several kinds ({', '.join(kinds)}); "
                      "pass --kind to pick one")


def discover(source: str | Path, kind: str = "auto", width: int | None = None,
             height: int | None = None, detector_factory=None) -> list[Unit]:
    """The units (videos) of a SOURCE.

    Parameters
    ----------
    source : path
        File or folder.
    kind : str
        One of :data:`KINDS`; ``auto`` guesses from file names.
    width, height : int, optional
        Image size, px (required for track CSVs; overrides the data otherwise; ignored
        for videos, whose size is read from the file).
    detector_factory : callable, optional
        Video only; default :class:`DefaultDetectorFactory`.
    """
    source = Path(source)
    if not source.exists():
        raise SourceError(f"SOURCE {source}: no such file or folder")
    if kind not in KINDS:
        raise SourceError(f"--kind: unknown kind {kind!r}; valid choices: {', '.join(KINDS)}")
    check_size(width, height)
    kind = detect_kind(source) if kind == "auto" else kind
    if kind == "endovis":
        units = endovis.discover(source, width, height)
    elif kind == "yolo":
        units = yolo.discover(source, width, height)
    elif kind == "track":
        units = track_csv.discover(source, width, height)
    else:
        units = video.discover(source, detector_factory)
    return units


def read_unit(unit: Unit, progress: Progress | None = None) -> TipRecords:
    """Run the reader of the unit's kind."""
    return READERS[unit.kind](unit, progress or (lambda n: None))
