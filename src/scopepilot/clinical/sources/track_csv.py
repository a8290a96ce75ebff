"""The CSV that ``scopepilot track`` writes: long format, one row per detected tip per frame.

Columns used: ``frame``, ``u_px``, ``v_px`` and ``class_name`` (or ``class_id``); other
columns (``time_s``, ``n_tips``, ``tip_index``, ``confidence``, ...) are ignored. A frame
without tips is one row with empty tip fields (``n_tips=0``); every frame in the file is
counted (the detector ran on it). The CSV has no image size: pass ``--width/--height``;
a tip outside that size leaves its frame out of the count (see
:mod:`scopepilot.clinical.records`). Each file is parsed when the units are made, so a
bad file (schema, a non-numeric or NaN/inf position) is an error before any work.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.sources.base import Progress, SourceError, Unit, read_text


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
                 height=height, frames_hint=len(_parse(f)[1])) for f in files]


def _frame(row: dict, path: Path, line: int) -> int:
    try:
        return int(float(row["frame"]))
    except (TypeError, ValueError, OverflowError):  # overflow: 'inf'
        raise SourceError(f"track CSV {path}, line {line}: 'frame' must be an integer, "
                          f"got {row['frame']!r}") from None


def _tip(row: dict, path: Path, line: int) -> tuple[float, float]:
    try:
        u, v = float(row["u_px"]), float(row["v_px"])
    except (TypeError, ValueError):
        u = v = math.nan
    if not (math.isfinite(u) and math.isfinite(v)):
        raise SourceError(f"track CSV {path}, line {line}: u_px, v_px must be finite numbers of pixels, "
                          f"got {row['u_px']!r}, {row['v_px']!r}; fix the row or leave both empty "
                          "for a frame without tips")
    return u, v


def _check_header(header: list[str], path: Path) -> None:
    missing = [c for c in ("frame", "u_px", "v_px") if c not in header]
    if missing or not ({"class_name", "class_id"} & set(header)):
        raise SourceError(f"track CSV {path}: missing column(s) "
                          f"{', '.join(missing or ['class_name or class_id'])}; expected the "
                          "`scopepilot track` schema frame,time_s,n_tips,tip_index,class_id,"
                          "class_name,confidence,u_px,v_px")


def _parse(path: Path) -> tuple[list[str], dict[int, list]]:
    """Class names in order of appearance, and the tips ``(u, v, class_index)`` of each frame."""
    text = read_text(path, "track CSV")
    reader = csv.DictReader(line for line in io.StringIO(text, newline="") if not line.startswith("#"))
    classes: list[str] = []
    by_frame: dict[int, list] = {}
    try:
        _check_header(reader.fieldnames or [], path)
        for i, row in enumerate(reader, start=2):
            tips = by_frame.setdefault(_frame(row, path, i), [])
            if not (row.get("u_px") or "").strip():
                continue  # a frame without tips
            u, v = _tip(row, path, i)
            name = (row.get("class_name") or "").strip() or f"class_{(row.get('class_id') or '?').strip()}"
            if name not in classes:
                classes.append(name)
            tips.append((u, v, classes.index(name)))
    except csv.Error as e:  # e.g. a NUL byte: not a CSV that `track` wrote
        raise SourceError(f"track CSV {path}: not a readable CSV ({e}); pass the file "
                          "`scopepilot track --csv` wrote") from None
    return classes, by_frame


def read(unit: Unit, progress: Progress) -> TipRecords:
    """Tips per frame of one track CSV."""
    classes, by_frame = _parse(Path(unit.path))
    frames = sorted(by_frame.items())
    progress(len(frames))
    return TipRecords.from_frames(unit.name, unit.width, unit.height, classes, frames)
