"""Small label files for the clinical tests: EndoVis'15 JSON, YOLO folders, track CSVs."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np


def write_endovis(path: Path, frames: list[list[tuple]]) -> Path:
    """An EndoVis'15 pose JSON: per frame a list of ``(tool_id, x, y)`` HeadPoints (x, y may be NaN)."""
    data = [{"class": "image", "filename": f"seq/img_{i + 1:06d}_raw.png",
             "annotations": [{"class": "HeadPoint", "id": tool, "x": x, "y": y} for tool, x, y in tips]}
            for i, tips in enumerate(frames)]
    path.write_text(json.dumps(data))  # json writes NaN as the bare word NaN, as Python reads it back
    return path


def write_yolo(root: Path, names: list[str], size: tuple[int, int] = (200, 100)) -> Path:
    """``root/labels/seq1`` with two label files, the image beside them in ``images/`` and ``data.yaml``."""
    (root / "labels" / "seq1").mkdir(parents=True, exist_ok=True)
    (root / "images" / "seq1").mkdir(parents=True, exist_ok=True)
    (root / "data.yaml").write_text(f"names: [{', '.join(names)}]\n")
    cv2.imwrite(str(root / "images" / "seq1" / "f_0001.png"), np.zeros((size[1], size[0], 3), np.uint8))
    (root / "labels" / "seq1" / "f_0001.txt").write_text("1 0.5 0.5 0.1 0.1\n0 0.75 0.25 0.1 0.1\n")
    (root / "labels" / "seq1" / "f_0002.txt").write_text("0 1.0 1.0 0.1 0.1\n")
    return root / "labels"
