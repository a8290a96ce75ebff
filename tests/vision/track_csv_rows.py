"""A track CSV read back for the tests without scopepilot's code, so that a figure is recomputed independently."""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path


def track_csv_frames(path: Path) -> dict[int, tuple[list[tuple[float, float]], tuple[float, float] | None]]:
    """Per frame of a ``scopepilot track`` CSV: its tips (the rows' ``u_px, v_px``) and fused point (``track_*``)."""
    frames: dict = defaultdict(lambda: ([], None))
    for row in csv.DictReader(path.open()):
        tips, _ = frames[int(row["frame"])]
        if int(row["n_tips"]):
            tips.append((float(row["u_px"]), float(row["v_px"])))
        fused = (float(row["track_u_px"]), float(row["track_v_px"])) if row["track_u_px"] else None
        frames[int(row["frame"])] = (tips, fused)
    return dict(frames)
