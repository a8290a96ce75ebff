"""The per-frame CSV of ``scopepilot track`` (long format; read by ``scopepilot.clinical``).

One row per detected tip per frame; a frame without tips is one row with ``n_tips = 0``
and empty tip fields. Columns start with the schema the clinical statistics rely on:
``frame,time_s,n_tips,tip_index,class_id,class_name,confidence,u_px,v_px``. Rows are
flushed after each frame, so an abort keeps everything computed so far.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from scopepilot.vision.pipeline import FrameResult

COLUMNS: tuple[str, ...] = (
    "frame", "time_s", "n_tips", "tip_index", "class_id", "class_name", "confidence", "u_px", "v_px",
    "box_u_px", "box_v_px", "box_w_px", "box_h_px", "low_quality", "tip_d_px",
    "track_u_px", "track_v_px", "track_d_px", "n_held",
    "cmd_dir_x", "cmd_dir_y", "cmd_dir_z", "cmd_speed_m_s", "status",
)


@dataclass(frozen=True)
class FrameCommand:
    """What the camera would be commanded for a frame (open loop).

    Attributes
    ----------
    velocity : ndarray (3,)
        Lens velocity in ``{cam}`` (m/s); zero when nothing is tracked or inside r.
    track_d_px : float or None
        Distance of the tracking point from the principal point (px).
    """

    velocity: np.ndarray
    track_d_px: float | None

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.velocity))

    @property
    def direction(self) -> np.ndarray:
        s = self.speed
        return self.velocity / s if s > 0 else np.zeros(3)


def _f(x: float | None, nd: int = 3) -> str:
    return "" if x is None else f"{x:.{nd}f}"


class TrackCsvWriter:
    """Writes and flushes the track CSV row by row.

    Parameters
    ----------
    path : path
        Output file (its folder is created).
    principal_point : (float, float)
        ``(u0, v0)`` for the per-tip distance ``d``.
    """

    def __init__(self, path: str | Path, principal_point: tuple[float, float] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: TextIO = self.path.open("w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(COLUMNS)
        self._fh.flush()
        self.principal_point = principal_point
        self.rows = 0

    def write_frame(self, frame: int, time_s: float, result: FrameResult | None, command: FrameCommand | None,
                    status: str = "ok") -> None:
        """Write the rows of one frame (``result=None``: the frame could not be processed)."""
        tips = result.tips if result is not None else []
        tp = result.tracking_point if result is not None else None
        held = result.tracked.held if result is not None and result.tracked is not None else 0
        track = [_f(tp.u if tp else None), _f(tp.v if tp else None),
                 _f(command.track_d_px if command and tp else None), held]
        if command is not None:
            d = command.direction
            cmd = [f"{d[0]:.6f}", f"{d[1]:.6f}", f"{d[2]:.6f}", f"{command.speed:.6f}"]
        else:
            cmd = ["", "", "", ""]
        if not tips:
            status = status if status != "ok" else "no_tips"
            self._w.writerow([frame, f"{time_s:.4f}", 0, "", "", "", "", "", "", "", "", "", "", "", "",
                              *track, *cmd, status])
        for k, t in enumerate(tips):
            det = t.detection
            d_tip = None
            if self.principal_point is not None:
                d_tip = float(np.hypot(t.u - self.principal_point[0], t.v - self.principal_point[1]))
            self._w.writerow([
                frame, f"{time_s:.4f}", len(tips), k, det.class_id, det.class_name, f"{det.confidence:.4f}",
                _f(t.u), _f(t.v), _f(det.u), _f(det.v), _f(det.w), _f(det.h), int(t.low_quality), _f(d_tip),
                *track, *cmd, status,
            ])
        self._fh.flush()
        self.rows += max(1, len(tips))

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> "TrackCsvWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
