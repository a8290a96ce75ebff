"""COCO reader: ``images`` (``file_name``, ``width``, ``height``), ``annotations`` (``bbox``), ``categories``.

SOURCE is one JSON file, or a folder: every ``*.json`` in it and in its ``annotations/``
is read (a COCO export often has one file per split; the split here is by group anyway).
An image's ``file_name`` is looked up beside its JSON file, then under the root (SOURCE, or
for a file the folder above ``annotations/``, else its own folder), then under root/images. ``bbox`` is ``[x, y, w, h]`` (px) from the top-left pixel edge, COCO's own
convention, so the box is ``x … x + w``. Images listed without annotations are frames with
no box (COCO lists every image it labelled). Crowd annotations (``iscrowd: 1``) mark a
region of many objects, not one instrument: they are skipped and counted (``crowd_boxes_skipped``).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from scopepilot.datasets.image_size import check_size
from scopepilot.datasets.records import DatasetError, Frame, Source, frame_size, make_box


def source_root(source: Path) -> Path:
    """The folder the images of a COCO source lie under: SOURCE, or a file's folder (the one above
    ``annotations/``, COCO's own layout)."""
    if not source.is_file():
        return source
    return source.parent.parent if source.parent.name == "annotations" else source.parent


def _files(source: Path) -> tuple[list[Path], Path]:
    """The JSON files of a COCO source and its root folder."""
    if source.is_file():
        return [source], source_root(source)
    files = sorted(source.glob("*.json")) + sorted((source / "annotations").glob("*.json"))
    if not files:
        raise DatasetError(f"SOURCE: no *.json COCO file in {source} or {source / 'annotations'}")
    return files, source


def _load(path: Path) -> dict:
    """One COCO file as a mapping; malformed JSON or a wrong top level is a one-line error naming it."""
    try:
        data = json.loads(path.read_bytes().decode("utf-8-sig"))
    except OSError as err:
        raise DatasetError(f"{path}: cannot be read ({err.strerror or err})") from None
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: is not UTF-8 text; a COCO file is JSON") from None
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path}: is not valid JSON (line {err.lineno}, column {err.colno}: {err.msg})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: the top level is a {type(data).__name__}, not a COCO object")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise DatasetError(f"{path}: '{key}' is missing or not a list")
    return data


def _field(entry, key: str, kinds: tuple, where: str):
    """``entry[key]``, checked to be one of ``kinds`` (a bool is no number)."""
    if not isinstance(entry, dict) or key not in entry:
        raise DatasetError(f"{where}: '{key}' is missing")
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, kinds):
        raise DatasetError(f"{where}: '{key}' is {value!r}, not a {' or '.join(k.__name__ for k in kinds)}")
    return value


def _categories(data: dict, path: Path) -> dict[int, str]:
    """Category id → name."""
    cats = {}
    for k, c in enumerate(data["categories"]):
        where = f"{path} (categories[{k}])"
        cats[_field(c, "id", (int,), where)] = _field(c, "name", (str,), where)
    return cats


def _boxes(data: dict, path: Path, cats: dict[int, str], ids: set) -> tuple[dict[int, list], int]:
    """Image id → its boxes (px), and the number of crowd annotations skipped."""
    per_image: dict[int, list] = {}
    crowd = 0
    for k, a in enumerate(data["annotations"]):
        where = f"{path} (annotations[{k}])"
        image_id = _field(a, "image_id", (int, str), where)
        if image_id not in ids:
            raise DatasetError(f"{where}: image_id {image_id!r} is not in 'images'")
        cat = _field(a, "category_id", (int,), where)
        if cat not in cats:
            raise DatasetError(f"{where}: category_id {cat} is not in 'categories'")
        if a.get("iscrowd"):
            crowd += 1
            continue
        bbox = _field(a, "bbox", (list,), where)
        if len(bbox) != 4 or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in bbox):
            raise DatasetError(f"{where}: bbox {bbox!r} is not four numbers [x, y, w, h] (px)")
        x, y, w, h = (float(v) for v in bbox)
        per_image.setdefault(image_id, []).append(make_box(cats[cat], x, y, x + w, y + h, where))
    return per_image, crowd


def _image_path(name: str, path: Path, root: Path, where: str) -> Path:
    """The file of an image entry: beside the JSON, under SOURCE, or under SOURCE/images."""
    candidates = list(dict.fromkeys([path.parent / name, root / name, root / "images" / name]))
    for c in candidates:
        if c.is_file():
            return c
    raise DatasetError(f"{where}: image {name} is in none of {', '.join(str(c.parent) for c in candidates)}")


def read_file(path: Path, root: Path) -> tuple[list[Frame], int]:
    """The frames of one COCO file (sizes checked against the images) and its crowd count."""
    data = _load(path)
    cats = _categories(data, path)
    entries = {}
    for k, im in enumerate(data["images"]):
        where = f"{path} (images[{k}])"
        image_id = _field(im, "id", (int, str), where)
        if image_id in entries:
            raise DatasetError(f"{where}: image id {image_id!r} is listed twice")
        entries[image_id] = (im, where)
    per_image, crowd = _boxes(data, path, cats, set(entries))
    frames = []
    for image_id, (im, where) in entries.items():
        image = _image_path(_field(im, "file_name", (str,), where), path, root, where)
        width, height = frame_size(_field(im, "width", (int, float), where),
                                   _field(im, "height", (int, float), where), where)
        check_size(image, width, height, path)
        frames.append(Frame(image=image, width=width, height=height,
                            boxes=tuple(per_image.get(image_id, ())), annotation=path))
    return frames, crowd


def read_coco(source: Path) -> Source:
    """Every image of every COCO file of ``source``, sorted by file name."""
    source = Path(source)
    files, root = _files(source)
    frames, notes = [], Counter()
    for f in files:
        got, crowd = read_file(f, root)
        frames += got
        notes["crowd_boxes_skipped"] += crowd
    return Source(sorted(frames, key=lambda fr: fr.image.name), {k: n for k, n in notes.items() if n})
