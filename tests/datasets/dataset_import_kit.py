"""Tiny generated sources for the `dataset import` tests: JPEGs, VOC XML, COCO JSON, YOLO labels."""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import cv2
import numpy as np
from typer.testing import CliRunner

from scopepilot.cli import app

#: three "videos" with sizes of their own (px), as in m2cai16 where every video differs
SIZES = {"v01": (96, 64), "v02": (120, 80), "v03": (80, 56)}
#: boxes (class, x0, y0, x1, y1) (px) of each frame; every one inside its frame
BOXES = {
    "v01_000001": [("Grasper", 10, 12, 40, 30), ("SpecimenBag", 50, 20, 90, 60)],
    "v01_000002": [("Hook", 5.5, 6.25, 33.5, 20.75)],
    "v02_000001": [("Grasper", 60, 40, 118, 79), ("Hook", 1, 1, 20, 15)],
    "v02_000002": [],
    "v03_000001": [("Grasper", 0, 0, 80, 56)],
    "v03_000002": [("SpecimenBag", 30, 10, 70, 50), ("Hook", 12, 30, 44, 52)],
}
CLASSES = "Grasper,Hook,SpecimenBag=drop"


def jpeg(path: Path, width: int, height: int) -> Path:
    """A small noisy JPEG of ``width`` × ``height`` (px)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(zlib.crc32(path.name.encode()))
    cv2.imwrite(str(path), rng.integers(0, 255, (height, width, 3), dtype=np.uint8))
    return path


def voc_xml(name: str, width: int, height: int, boxes) -> str:
    """A VOC annotation as labelling tools write it."""
    objs = "".join(f"<object><name>{c}</name><difficult>0</difficult><bndbox><xmin>{x0}</xmin><ymin>{y0}</ymin>"
                   f"<xmax>{x1}</xmax><ymax>{y1}</ymax></bndbox></object>" for c, x0, y0, x1, y1 in boxes)
    return (f"<annotation><folder>VOC2007</folder><filename>{name}.jpg</filename><owner><name>0</name></owner>"
            f"<size><width>{width}</width><height>{height}</height><depth>3</depth></size>{objs}</annotation>")


def make_voc(root: Path, boxes=None, sizes=None) -> Path:
    """A VOC source (Annotations/, JPEGImages/) of ``boxes`` (default :data:`BOXES`)."""
    for name, bxs in (boxes or BOXES).items():
        w, h = (sizes or SIZES)[name[:3]]
        jpeg(root / "JPEGImages" / f"{name}.jpg", w, h)
        (root / "Annotations").mkdir(parents=True, exist_ok=True)
        (root / "Annotations" / f"{name}.xml").write_text(voc_xml(name, w, h, bxs))
    return root


def make_coco(root: Path, boxes=None) -> Path:
    """A COCO source: images/ and annotations/instances.json with ``[x, y, w, h]`` boxes (px)."""
    boxes = boxes or BOXES
    names = sorted({c for bxs in boxes.values() for c, *_ in bxs})
    cats = [{"id": k + 1, "name": n} for k, n in enumerate(names)]
    images, anns = [], []
    for k, (name, bxs) in enumerate(boxes.items()):
        w, h = SIZES[name[:3]]
        jpeg(root / "images" / f"{name}.jpg", w, h)
        images.append({"id": k + 1, "file_name": f"{name}.jpg", "width": w, "height": h})
        for c, x0, y0, x1, y1 in bxs:
            anns.append({"id": len(anns) + 1, "image_id": k + 1, "category_id": names.index(c) + 1,
                         "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0), "iscrowd": 0})
    (root / "annotations").mkdir(parents=True, exist_ok=True)
    (root / "annotations" / "instances.json").write_text(
        json.dumps({"images": images, "annotations": anns, "categories": cats}))
    return root


def make_yolo(root: Path, split_of=None, boxes=None, names=("Grasper", "Hook", "SpecimenBag")) -> Path:
    """A YOLO source: images/[split/], labels/[split/] and data.yaml; ``split_of(name)`` picks a folder."""
    for name, bxs in (boxes or BOXES).items():
        w, h = SIZES[name[:3]]
        sub = split_of(name) if split_of else ""
        jpeg(root / "images" / sub / f"{name}.jpg", w, h)
        rows = [f"{names.index(c)} {(x0 + x1) / 2 / w:.6f} {(y0 + y1) / 2 / h:.6f} {(x1 - x0) / w:.6f} "
                f"{(y1 - y0) / h:.6f}\n" for c, x0, y0, x1, y1 in bxs]
        (root / "labels" / sub).mkdir(parents=True, exist_ok=True)
        (root / "labels" / sub / f"{name}.txt").write_text("".join(rows))
    (root / "data.yaml").write_text("names:\n" + "".join(f"  {k}: {n}\n" for k, n in enumerate(names)))
    return root


def run_import(source: Path, fmt: str, out: Path, *extra: str, classes: str = CLASSES):
    """``scopepilot dataset import`` in-process; returns the click result."""
    args = ["dataset", "import", str(source), "--format", fmt, "--classes", classes, "--out", str(out), *extra]
    return CliRunner().invoke(app, args)


def one_line(result) -> str:
    """The command's output with Rich's wrapping undone."""
    return " ".join(result.output.split())


def read_back(out: Path) -> dict[str, tuple[str, list]]:
    """Every written frame: name → (split, boxes (class, x0, y0, x1, y1) px), de-normalised with the
    size of the written image itself (read by OpenCV, independent of the importer)."""
    import yaml

    names = yaml.safe_load((out / "data.yaml").read_text())["names"]
    frames = {}
    for label in sorted((out / "labels").glob("*/*.txt")):
        split = label.parent.name
        img = cv2.imread(str(out / "images" / split / f"{label.stem}.jpg"))
        h, w = img.shape[:2]
        boxes = []
        for row in label.read_text().split("\n"):
            if row.strip():
                c, cx, cy, bw, bh = row.split()
                cx, cy, bw, bh = float(cx) * w, float(cy) * h, float(bw) * w, float(bh) * h
                boxes.append((names[int(c)], cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2))
        frames[label.stem] = (split, boxes)
    return frames


def assert_round_trip(out: Path, expected=None, dropped=("SpecimenBag",), tol_px: float = 0.5) -> None:
    """Every kept source box is in the labels within ``tol_px`` (px), every dropped class is gone."""
    got = read_back(out)
    expected = expected or BOXES
    assert set(got) == set(expected)
    for name, boxes in expected.items():
        want = sorted(b for b in boxes if b[0] not in dropped)
        have = sorted(got[name][1])
        assert [b[0] for b in have] == [b[0] for b in want], name
        assert np.allclose(np.array([b[1:] for b in have]).reshape(-1, 4),
                           np.array([b[1:] for b in want], float).reshape(-1, 4), atol=tol_px), name
