"""YOLO reader: ``images/[split/]NAME.jpg``, ``labels/[split/]NAME.txt`` (``cls cx cy w h``, normalised), names.

Class names come from ``data.yaml`` (``names``, a list or index → name), else
``classes.txt`` (one a line), else the indices themselves (``"0"``, ``"1"`` …), which
``--classes`` then names. A frame's size is its image's (YOLO labels state none), read
from the file header. An image without a label file is a frame with no box (Ultralytics'
convention for background images), counted as ``images_without_label_file``.

``images/train``, ``images/val`` (or ``valid``) and ``images/test`` are the source's own
split: kept when no ``--train``/``--val``/``--test`` is given, after the leak check of
:func:`~scopepilot.datasets.split.source_splits`. Only detection rows (five values) are
read; a segment or pose row is refused, naming the file.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from scopepilot.datasets.image_size import image_size
from scopepilot.datasets.records import IMAGE_SUFFIXES, DatasetError, Frame, Source, make_box, parse_number

#: source split folders and the split each one is
SPLIT_FOLDERS = {"train": "train", "val": "val", "valid": "val", "test": "test"}


def _names_from_yaml(path: Path) -> list[str]:
    """``names`` of a data.yaml (list or index → name) in index order."""
    try:
        data = yaml.safe_load(path.read_bytes().decode("utf-8-sig"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise DatasetError(f"{path}: is not a readable YAML file ({type(err).__name__})") from None
    names = data.get("names") if isinstance(data, dict) else None
    if isinstance(names, dict) and all(isinstance(k, int) for k in names):
        if sorted(names) != list(range(len(names))):
            raise DatasetError(f"{path}: 'names' indices are not 0 … {len(names) - 1}")
        return [str(names[k]) for k in range(len(names))]
    if isinstance(names, list):
        return [str(n) for n in names]
    raise DatasetError(f"{path}: 'names' is missing or neither a list nor index: name pairs")


def class_names(source: Path) -> list[str] | None:
    """The source's class names in index order, None when it states none."""
    if (source / "data.yaml").is_file():
        return _names_from_yaml(source / "data.yaml")
    if (source / "classes.txt").is_file():
        try:
            return [ln.strip() for ln in (source / "classes.txt").read_text().splitlines() if ln.strip()]
        except (OSError, UnicodeDecodeError) as err:
            raise DatasetError(f"{source / 'classes.txt'}: cannot be read ({type(err).__name__})") from None
    return None


def _class(text: str, names: list[str] | None, where: str) -> str:
    """The class name of a row's first value (an index)."""
    value = parse_number(text, "the class index", where)
    if not value.is_integer() or value < 0:
        raise DatasetError(f"{where}: the class index {text!r} is not a whole number ≥ 0")
    idx = int(value)
    if names is None:
        return str(idx)
    if idx >= len(names):
        raise DatasetError(f"{where}: class index {idx} is beyond the {len(names)} names of the source")
    return names[idx]


def read_labels(path: Path, width: int, height: int, names: list[str] | None) -> tuple:
    """The boxes (px) of one label file for a ``width`` × ``height`` (px) frame."""
    try:
        lines = path.read_bytes().decode("utf-8-sig").splitlines()
    except OSError as err:
        raise DatasetError(f"{path}: cannot be read ({err.strerror or err})") from None
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: is not a text label file (cls cx cy w h rows)") from None
    boxes = []
    for n, line in enumerate(lines, start=1):
        values = line.split()
        if not values:
            continue
        where = f"{path} (row {n})"
        if len(values) != 5:
            raise DatasetError(f"{where}: {len(values)} values; a detection row is 'cls cx cy w h' "
                               "(segment and pose rows are not read)")
        cls = _class(values[0], names, where)
        cx, cy, w, h = (parse_number(v, "a coordinate", where) for v in values[1:])
        boxes.append(make_box(cls, (cx - w / 2) * width, (cy - h / 2) * height,
                              (cx + w / 2) * width, (cy + h / 2) * height, where))
    return tuple(boxes)


def _split_of(image: Path, images: Path) -> str | None:
    """The source split of an image: the folder right under images/, when it is a split name."""
    rel = image.relative_to(images).parts
    return SPLIT_FOLDERS.get(rel[0]) if len(rel) > 1 else None


def read_yolo(source: Path) -> Source:
    """Every image of a YOLO folder with its boxes, sorted by path."""
    source = Path(source)
    images = source / "images"
    if not images.is_dir():
        raise DatasetError(f"SOURCE: {source} has no images/ folder (a YOLO source holds images/ and labels/)")
    names = class_names(source)
    files = sorted(p for p in images.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise DatasetError(f"SOURCE: no image under {images}")
    frames, unlabelled = [], 0
    for img in files:
        label = (source / "labels" / img.relative_to(images)).with_suffix(".txt")
        width, height = image_size(img)
        boxes = read_labels(label, width, height, names) if label.is_file() else ()
        unlabelled += not label.is_file()
        frames.append(Frame(image=img, width=width, height=height, boxes=boxes, annotation=label,
                            split=_split_of(img, images)))
    return Source(frames, {"images_without_label_file": unlabelled} if unlabelled else {})
