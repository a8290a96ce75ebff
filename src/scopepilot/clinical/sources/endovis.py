"""EndoVis'15 pose labels (surgical-vision/EndoVisPoseAnnotation): HeadPoint = instrument tip.

One JSON file is one video sequence: a list of frames ``{"filename", "annotations": [...]}``.
Choices (documented in docs/clinical.md):

- Only labelled frames count; an unlabelled frame has ``"annotations": []`` and is skipped
  (it is not a frame with 0 instruments). A labelled frame without HeadPoint is counted
  as a frame with 0 tips and reported (``labelled_frames_without_headpoint``).
- The instrument count of a frame is its number of HeadPoints.
- ``id`` → class: tool1 right clasper, tool2 left clasper, tool3 right scissor, tool4
  left scissor; another id string is used as its own class. A HeadPoint without ``id`` is
  assigned to the class ``unknown`` and counted (``headpoints_without_id``); every
  annotation without ``id`` is counted too (``annotations_without_id``).
- Two HeadPoints with the same id in one frame (a labelling slip that occurs in the
  training set) are both kept, and the frame is reported (``frames_with_duplicate_id``).
- A HeadPoint at NaN/inf is a corrupt file: an error naming the file, frame and field,
  raised when the units are made (before any work). A HeadPoint outside the 720×576
  image leaves its frame out of the count (see :mod:`scopepilot.clinical.records`). A
  HeadPoint without numeric x/y is skipped and counted (``headpoints_without_xy``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.sources.base import Progress, SourceError, Unit, frame_number, read_text

WIDTH, HEIGHT = 720, 576
"""EndoVis'15 frame size, px."""
ID_CLASSES = {"tool1": "right clasper", "tool2": "left clasper",
              "tool3": "right scissor", "tool4": "left scissor"}
UNKNOWN = "unknown"
TIP_CLASS = "HeadPoint"


def discover(source: Path, width: int | None, height: int | None) -> list[Unit]:
    """One unit per ``*.json`` file (``source`` itself, or every one below a folder)."""
    files = [source] if source.is_file() else sorted(source.rglob("*.json"))
    if not files:
        raise SourceError(f"SOURCE {source}: no EndoVis'15 *.json label files found")
    root = source.parent if source.is_file() else source
    units = [Unit(kind="endovis", path=str(f), name=str(f.relative_to(root)), width=width,
                  height=height) for f in files]
    return [Unit(**{**u.__dict__, "frames_hint": count_frames(u)}) for u in units]


def _load(path: str) -> list:
    """The list of frames of a label file; :class:`SourceError` for anything else."""
    text = read_text(Path(path), "EndoVis label file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise SourceError(f"EndoVis label file {path}: not valid JSON ({e}); "
                          "pass the train*_labels.json files unchanged") from None
    except RecursionError:  # absurdly deep nesting: no label file looks like this
        raise SourceError(f"EndoVis label file {path}: JSON nested too deeply to be a label file; "
                          "pass the train*_labels.json files unchanged") from None
    if not isinstance(data, list):
        raise SourceError(f"EndoVis label file {path}: expected a JSON list of frames, "
                          f"got {type(data).__name__}")
    for i, entry in enumerate(data):
        _check_frame(entry, path, i)
    return data


def _check_frame(entry, path: str, index: int) -> None:
    """A frame's annotations must be a list, and no HeadPoint may sit at NaN/inf."""
    annotations = entry.get("annotations") if isinstance(entry, dict) else None
    where = f"EndoVis label file {path}, frame {index}"
    if annotations is not None and not isinstance(annotations, list):
        raise SourceError(f"{where}: 'annotations' must be a list, got {type(annotations).__name__}")
    for a in annotations or ():
        xy = _xy(a) if isinstance(a, dict) and a.get("class") == TIP_CLASS else None
        if xy is not None and not all(map(math.isfinite, xy)):
            raise SourceError(f"{where} ({entry.get('filename', '?')}): HeadPoint {a.get('id', '')!s} has "
                              f"x={xy[0]}, y={xy[1]}; a tip position must be a finite number of pixels: "
                              "fix or delete that annotation")


def _xy(annotation: dict) -> tuple[float, float] | None:
    """The annotation's ``(x, y)`` px, or None when either is missing or not a number."""
    try:
        return float(annotation["x"]), float(annotation["y"])
    except (KeyError, TypeError, ValueError, OverflowError):  # overflow: a 400-digit integer
        return None


def count_frames(unit: Unit) -> int:
    """Labelled frames of the file (the progress total)."""
    return sum(1 for e in _load(unit.path) if isinstance(e, dict) and e.get("annotations"))


def read(unit: Unit, progress: Progress) -> TipRecords:
    """Tips of the labelled frames of one EndoVis'15 JSON file."""
    data = _load(unit.path)
    classes = list(ID_CLASSES.values())
    notes = dict(annotations_without_id=0, headpoints_without_id=0,
                 labelled_frames_without_headpoint=0, frames_with_duplicate_id=0,
                 headpoints_without_xy=0, unlabelled_frames=0)
    frames = []
    for i, entry in enumerate(data):
        annotations = entry.get("annotations") if isinstance(entry, dict) else None
        if not annotations:
            notes["unlabelled_frames"] += 1
            continue
        fname = str(entry.get("filename", ""))
        frame_no = frame_number(Path(fname).stem, i + 1) if fname else i + 1
        tips, ids = [], []
        for a in annotations:
            if not isinstance(a, dict):
                continue
            tool = a.get("id")
            if not tool:
                notes["annotations_without_id"] += 1
            if a.get("class") != TIP_CLASS:
                continue
            xy = _xy(a)
            if xy is None:
                notes["headpoints_without_xy"] += 1
                continue
            x, y = xy
            if not tool:
                notes["headpoints_without_id"] += 1
                name = UNKNOWN
            else:
                name = ID_CLASSES.get(str(tool), str(tool))
                ids.append(tool)
            if name not in classes:
                classes.append(name)
            tips.append((x, y, classes.index(name)))
        if not tips:
            notes["labelled_frames_without_headpoint"] += 1
        if len(ids) != len(set(ids)):
            notes["frames_with_duplicate_id"] += 1
        frames.append((frame_no, tips))
        progress(1)
    if UNKNOWN in classes:  # keep "unknown" last, after the named tools
        order = [c for c in classes if c != UNKNOWN] + [UNKNOWN]
        remap = {classes.index(c): order.index(c) for c in classes}
        frames = [(f, [(x, y, remap[c]) for x, y, c in t]) for f, t in frames]
        classes = order
    return TipRecords.from_frames(unit.name, unit.width or WIDTH, unit.height or HEIGHT,
                                  classes, frames, notes)
