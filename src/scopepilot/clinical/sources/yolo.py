"""YOLO-format label folders: one ``.txt`` per frame, lines ``class cx cy w h [conf]`` (normalized).

The tip is the box centre ``(cx·W, cy·H)``. Every label file is a counted frame; an
empty file is a frame with 0 instruments (YOLO's way of writing a negative frame). A
folder of label files is one video. Image size: ``--width/--height``, else the size of
the first image found beside the labels (same stem, in the same folder or in the
``images`` folder that mirrors ``labels``), assumed constant within the folder. A box
centre at NaN/inf or outside [0, 1] (pixel boxes, not YOLO's normalized ones) is an error
naming the file and line. Class
names: ``classes.txt`` or the ``names`` of a ``data.yaml``/``dataset.yaml`` in the folder
or up to two folders above, else ``class_<id>``. Size and names are resolved when the
units are made, so that they are part of the cache key: a changed ``classes.txt`` or image
size recomputes the folder instead of reusing a stale result.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import yaml

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.sources.base import (MAX_IMAGE_PX, Progress, SourceError, Unit, frame_number,
                                              read_text)

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
NOT_LABELS = {"classes.txt", "README.txt", "readme.txt"}


def label_files(folder: Path) -> list[Path]:
    """Label files directly in ``folder``, sorted by name."""
    return sorted(p for p in folder.glob("*.txt") if p.name not in NOT_LABELS)


def discover(source: Path, width: int | None, height: int | None) -> list[Unit]:
    """One unit per folder (``source`` or below it) that holds label files."""
    if not source.is_dir():
        raise SourceError(f"SOURCE {source}: a YOLO source must be a folder of .txt label files")
    folders = [d for d in [source, *sorted(p for p in source.rglob("*") if p.is_dir())]
               if label_files(d)]
    if not folders:
        raise SourceError(f"SOURCE {source}: no YOLO .txt label files found")
    return [_unit(source, d, width, height) for d in folders]


def _unit(source: Path, folder: Path, width: int | None, height: int | None) -> Unit:
    """The unit of one label folder, with its image size and class names resolved."""
    w, h = (width, height) if width else image_size(folder)
    labels = label_files(folder)
    return Unit(kind="yolo", path=str(folder), name=str(folder.relative_to(source)) or ".",
                width=w, height=h, frames_hint=len(labels),
                class_map=tuple(sorted(class_names(folder).items())),
                files=tuple(str(p) for p in labels))


def _image_for(label: Path) -> Path | None:
    candidates = [label.parent]
    parts = list(label.parent.parts)
    if "labels" in parts:
        i = len(parts) - 1 - parts[::-1].index("labels")
        candidates.append(Path(*parts[:i], "images", *parts[i + 1:]))
    for folder in candidates:
        for ext in IMAGE_EXTS:
            p = folder / (label.stem + ext)
            if p.is_file():
                return p
    return None


def image_size(folder: Path) -> tuple[int, int]:
    """(width, height) of the first image found for the folder's labels."""
    for label in label_files(folder):
        img = _image_for(label)
        if img is not None:
            im = cv2.imread(str(img), cv2.IMREAD_UNCHANGED)
            if im is None or not (1 <= im.shape[0] <= MAX_IMAGE_PX and 1 <= im.shape[1] <= MAX_IMAGE_PX):
                raise SourceError(f"image {img}: cannot be read; pass --width and --height")
            return int(im.shape[1]), int(im.shape[0])
    raise SourceError(f"YOLO folder {folder}: no image beside the labels to take the size from; "
                      "pass --width and --height")


def class_names(folder: Path) -> dict[int, str]:
    """Class id → name from classes.txt or data.yaml near ``folder`` (empty when none)."""
    for d in (folder, folder.parent, folder.parent.parent):
        txt = d / "classes.txt"
        if txt.is_file():
            lines = read_text(txt, "YOLO class list").splitlines()
            return {i: n.strip() for i, n in enumerate(lines) if n.strip()}
        for name in ("data.yaml", "dataset.yaml"):
            y = d / name
            if y.is_file():
                return _yaml_names(y)
    return {}


def _yaml_names(path: Path) -> dict[int, str]:
    """The ``names`` of a YOLO data set yaml (list or id → name mapping); {} when it has none."""
    try:
        data = yaml.safe_load(read_text(path, "YOLO data set file"))
    except yaml.YAMLError as e:
        raise SourceError(f"YOLO data set file {path}: not valid YAML ({str(e).splitlines()[0]}); "
                          "fix it or write the class names into classes.txt") from None
    names = data.get("names") if isinstance(data, dict) else None
    if isinstance(names, list):
        return dict(enumerate(map(str, names)))
    if isinstance(names, dict):
        try:
            return {int(k): str(v) for k, v in names.items()}
        except (TypeError, ValueError):
            raise SourceError(f"YOLO data set file {path}: 'names' keys must be class ids "
                              f"(integers), got {list(names)[:5]!r}") from None
    return {}


def read(unit: Unit, progress: Progress) -> TipRecords:
    """Box centres of every label file of one folder."""
    folder = Path(unit.path)
    w, h = (unit.width, unit.height) if unit.width else image_size(folder)
    names = dict(unit.class_map) if unit.class_map else class_names(folder)
    classes: list[str] = []
    frames = []
    for i, label in enumerate(label_files(folder)):
        tips = []
        for j, line in enumerate(read_text(label, "YOLO label").splitlines(), start=1):
            fields = line.split()
            if not fields:
                continue
            try:
                cid = int(float(fields[0]))
                cx, cy = float(fields[1]), float(fields[2])
                if len(fields) < 5:
                    raise ValueError
            except (ValueError, IndexError, OverflowError):  # overflow: class 'inf'
                raise SourceError(f"YOLO label {label}, line {j}: expected 'class cx cy w h', "
                                  f"got {line!r}") from None
            if not (math.isfinite(cx) and math.isfinite(cy)):
                raise SourceError(f"YOLO label {label}, line {j}: cx, cy must be finite numbers in "
                                  f"[0, 1], got {cx}, {cy}; fix or delete the line")
            if not (0.0 <= cx <= 1.0 and 0.0 <= cy <= 1.0):
                raise SourceError(f"YOLO label {label}, line {j}: cx, cy must be normalized to "
                                  f"[0, 1], got {cx}, {cy}; convert pixel boxes first")
            name = names.get(cid, f"class_{cid}")
            if name not in classes:
                classes.append(name)
            tips.append((cx * w, cy * h, classes.index(name)))
        frames.append((frame_number(label.stem, i), tips))
        progress(1)
    # order classes by id as the dataset defines them, not by first appearance
    by_id = {v: k for k, v in names.items()}
    order = sorted(classes, key=lambda c: (by_id.get(c, 10**9), c))
    remap = {classes.index(c): order.index(c) for c in classes}
    frames = [(f, [(x, y, remap[c]) for x, y, c in t]) for f, t in frames]
    return TipRecords.from_frames(unit.name, w, h, order, frames)
