"""Annotation of a tracked frame: ROIs, tip barycenters, tracking point, r/R circles, command."""

from __future__ import annotations

import cv2
import numpy as np

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.vision.pipeline import FrameResult
from scopepilot.vision.track_csv import FrameCommand

_CLASS_COLOURS = [(0, 255, 0), (255, 200, 0), (255, 0, 255), (0, 200, 255)]


def draw_overlay(image: np.ndarray, camera: PinholeCamera, result: FrameResult | None,
                 command: FrameCommand | None, r_px: float, R_px: float, v_max: float, status: str = "") -> np.ndarray:
    """Draw onto ``image`` (in place) and return it.

    Held tips (``result.tracked``, not found in this frame) are orange crosses; the
    tracking point (red ×) is the weighted mean of the found and held tips. The arrow from the principal point shows the commanded lateral direction ``(x, y)``
    of the lens velocity in ``{cam}`` (x right, y down, so it points where the image
    centre will move); its length is ``speed / V_max × R``.
    """
    c = (int(round(camera.u0)), int(round(camera.v0)))
    cv2.circle(image, c, int(round(r_px)), (255, 255, 255), 1, cv2.LINE_AA)
    cv2.circle(image, c, int(round(R_px)), (200, 200, 200), 1, cv2.LINE_AA)
    cv2.drawMarker(image, c, (255, 255, 255), cv2.MARKER_CROSS, 10, 1)
    if result is not None:
        for tip in result.tips:
            d = tip.detection
            col = _CLASS_COLOURS[d.class_id % len(_CLASS_COLOURS)]
            x1, y1, x2, y2 = (int(round(x)) for x in d.xyxy)
            cv2.rectangle(image, (x1, y1), (x2, y2), col, 1)
            cv2.putText(image, f"{d.class_name} {d.confidence:.2f}", (x1, max(10, y1 - 3)),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, col, 1, cv2.LINE_AA)
            tip_col = (0, 140, 255) if tip.low_quality else (255, 255, 0)  # orange = fallback
            cv2.circle(image, (int(round(tip.u)), int(round(tip.v))), 3, tip_col, -1, cv2.LINE_AA)
        if result.tracked is not None:  # tips held from earlier frames (vision/tip_tracks.py)
            for u, v in result.tracked.held_uv:
                cv2.drawMarker(image, (int(round(u)), int(round(v))), (0, 165, 255), cv2.MARKER_CROSS, 12, 2)
        tp = result.tracking_point
        if tp is not None:
            cv2.drawMarker(image, (int(round(tp.u)), int(round(tp.v))), (0, 0, 255), cv2.MARKER_TILTED_CROSS, 14, 2)
    text = status
    if command is not None:
        speed = command.speed
        dxy = command.direction[:2]
        if speed > 0 and np.linalg.norm(dxy) > 0:
            length = R_px * min(speed / v_max, 1.0)
            end = np.array(c) + length * dxy / np.linalg.norm(dxy)
            cv2.arrowedLine(image, c, (int(round(end[0])), int(round(end[1]))), (0, 0, 255), 2, cv2.LINE_AA, 0, 0.15)
        d = "-" if command.track_d_px is None else f"{command.track_d_px:.0f}px"
        text = f"d={d} v={1000 * speed:.0f}mm/s {status}".strip()
    if text:
        cv2.putText(image, text, (8, camera.height - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return image
