"""The CSV that ``scopepilot track`` writes: long format, one row per detected tip per frame.

Columns used: ``frame``, ``u_px``, ``v_px`` and ``class_name`` (or ``class_id``); other
columns (``time_s``, ``n_tips``, ``tip_index``, ``confidence``, ...) are ignored. A frame
without tips is one row with empty tip fields (``n_tips=0``); every frame in the file is
counted (the detector ran on it). The CSV has no image size: pass ``--width/--height``.
"""

from __future__ import annotations

import csv
from pathlib import Path

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.sources.base import Progress, SourceError, Unit


def discover(source: Path, width: int | None, height: int | None) -> list[Unit]:
    """One unit per CSV file; the image size flags are required."""
    if width is None or height is None:
        raise SourceError(f"SOURCE {source}: a `scopepilot track` CSV has no image size; "
                          "pass --width and --height (the video's size in pixels)")
    files = [source] if source.is_file() else sorted(source.rglob("*.csv"))
    if not files:
        raise SourceError(f"SOURCE {source}: no .csv files found")
    root = source.parent if source.is_file() else source
    return [Unit(kind="track", path=str(f), name=str(f.relative_to(root)), width=width,
                 height=height) for f in files]


def read(unit: Unit, progress: Progress) -> TipRecords:
    """Tips per frame of one track CSV."""
    path = Path(unit.path)
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(line for line in f if not line.startswith("#"))
        header = reader.fieldnames or []
        missing = [c for c in ("frame", "u_px", "v_px") if c not in header]
        if missing or not ({"class_name", "class_id"} & set(header)):
            raise SourceError(f"track CSV {path}: missing column(s) "
                              f"{', '.join(missing or ['class_name or class_id'])}; expected the "
                              "`scopepilot track` schema frame,time_s,n_tips,tip_index,class_id,"
                              "class_name,confidence,u_px,v_px")
        classes: list[str] = []
        by_frame: dict[int, list] = {}
        for i, row in enumerate(reader, start=2):
            try:
                frame = int(float(row["frame"]))
            except (TypeError, ValueError):
                raise SourceError(f"track CSV {path}, line {i}: 'frame' must be an integer, "
                                  f"got {row['frame']!r}") from None
            tips = by_frame.setdefault(frame, [])
            if not (row.get("u_px") or "").strip():
                continue  # a frame without tips
            try:
                u, v = float(row["u_px"]), float(row["v_px"])
            except (TypeError, ValueError):
                raise SourceError(f"track CSV {path}, line {i}: u_px, v_px must be numbers") from None
            name = (row.get("class_name") or "").strip() or f"class_{(row.get('class_id') or '?').strip()}"
            if name not in classes:
                classes.append(name)
            tips.append((u, v, classes.index(name)))
    frames = sorted(by_frame.items())
    progress(len(frames))
    return TipRecords.from_frames(unit.name, unit.width, unit.height, classes, frames)
