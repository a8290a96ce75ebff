"""The YOLO detection layout that ``scopepilot train`` (Ultralytics) and ``detect-eval`` read.

Layout of ``out/``::

    images/{train,val,test}/NAME.jpg   the source frames, hard-linked (same file system) or copied
    labels/{train,val,test}/NAME.txt   one ``cls cx cy w h`` row per box, normalised to that frame's size
    data.yaml                          ``path`` (absolute), ``train``/``val``/``test``, ``names``
    import.json                        what was imported, the counts, and ``status``

Every file is written whole (a temporary file renamed into place). ``import.json`` is
written first with ``"status": "running"`` and rewritten last, after ``data.yaml``; an
interrupted import leaves ``"status": "interrupted"`` and no ``data.yaml``, so a partial
folder never looks like a finished data set to a trainer.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path

import yaml

from scopepilot.datasets.records import Box, DatasetError
from scopepilot.datasets.split import SPLITS
from scopepilot.outputs import atomic_path, atomic_write_text

#: the tool named in import.json; a folder whose import.json lacks it is not cleared
WRITTEN_BY = "scopepilot dataset import"
#: what this writer owns in ``out/`` besides the split folders
DATA_YAML, REPORT = "data.yaml", "import.json"


def yolo_row(index: int, box: Box, width: int, height: int) -> str:
    """The YOLO row ``cls cx cy w h`` of ``box`` (px) in a ``width`` × ``height`` (px) frame.

    Six decimals keep the row within 0.001 px of the box for frames up to 1,000 px.

    >>> yolo_row(2, Box("Hook", 10.0, 20.0, 50.0, 40.0), 200, 100)
    '2 0.150000 0.300000 0.200000 0.200000'
    """
    cx, cy = (box.x0 + box.x1) / 2.0 / width, (box.y0 + box.y1) / 2.0 / height
    w, h = (box.x1 - box.x0) / width, (box.y1 - box.y0) / height
    return f"{index} {cx:.6f} {cy:.6f} {w:.6f} {h:.6f}"


def _ours(out: Path) -> bool:
    """Whether ``out/import.json`` was written by this importer."""
    try:
        return json.loads((out / REPORT).read_text()).get("written_by") == WRITTEN_BY
    except (OSError, ValueError, AttributeError):
        return False


def prepare(out: Path) -> None:
    """Clear what an earlier import wrote into ``out`` (split folders, data.yaml, Ultralytics caches).

    A folder holding ``images/``, ``labels/`` or ``data.yaml`` of some other origin is
    refused: mixing its frames with the import's would corrupt both. Other files are kept.
    """
    held = [n for n in ("images", "labels", DATA_YAML) if (out / n).exists()]
    if held and not _ours(out):
        raise DatasetError(f"--out: {out} already holds {', '.join(held)} not written by `dataset import`; "
                           "choose an empty folder or remove them")
    for sub in ("images", "labels"):
        for split in SPLITS:
            if (out / sub / split).is_dir():
                shutil.rmtree(out / sub / split)
    for stale in [out / DATA_YAML, *(out / "labels").glob("*.cache")]:
        with contextlib.suppress(FileNotFoundError):
            stale.unlink()
    for sub in ("images", "labels"):
        (out / sub).mkdir(parents=True, exist_ok=True)


def place_image(src: Path, dst: Path, link: bool = True) -> str:
    """Put the source image ``src`` at ``dst``: a hard link when allowed, else a copy.

    The link (or copy) is made under a temporary name and renamed into place, so ``dst``
    is whole or absent. The source is only ever read. Returns ``"linked"`` or ``"copied"``.
    """
    if link:
        tmp = dst.with_name(f".{dst.name}.{os.getpid()}.part")
        try:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.link(src, tmp)
            os.replace(tmp, dst)
            return "linked"
        except OSError:  # another file system, a file system without links, or too many links
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
    return "copied"


def write_frame(out: Path, split: str, image: Path, rows: list[str], link: bool = True) -> str:
    """Write one frame's image and label file into ``split``; returns how the image was placed."""
    for sub in ("images", "labels"):
        (out / sub / split).mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "labels" / split / f"{image.stem}.txt", "".join(r + "\n" for r in rows))
    return place_image(image, out / "images" / split / image.name, link)


def write_data_yaml(out: Path, names: tuple[str, ...], splits: list[str]) -> Path:
    """``data.yaml`` for Ultralytics: the absolute ``path``, each split's image folder, ``names``."""
    data = {"path": str(out.resolve())}
    data.update({s: f"images/{s}" for s in SPLITS if s in splits})
    data["names"] = dict(enumerate(names))
    path = out / DATA_YAML
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False, allow_unicode=True))
    return path


def write_report(out: Path, report: dict) -> Path:
    """``import.json`` (the report, with its ``status``), written whole."""
    path = out / REPORT
    atomic_write_text(path, json.dumps({"written_by": WRITTEN_BY, **report}, indent=1) + "\n")
    return path
