"""The annotated endoscope view of a vision run: r and R circles, detections, tips, tracking point, command."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scopepilot.camera.pinhole import PinholeCamera


def annotate(image: np.ndarray, camera: PinholeCamera, r_px: float, R_px: float, boxes: np.ndarray,
             found_uv: np.ndarray, true_uv: np.ndarray, v_track_cam: np.ndarray | None, t: float,
             held: bool) -> np.ndarray:
    """Draw the overlay on a copy of ``image`` (BGR).

    Cyan boxes: detections; green crosses: perceived tips; white rings: true tips; yellow
    dot: tracking point (mean of the perceived tips); magenta arrow: the lateral tracking
    command ``v_track`` in the image plane (camera x right, y down).
    """
    img = image.copy()
    c = (int(round(camera.u0)), int(round(camera.v0)))
    cv2.circle(img, c, int(r_px), (200, 200, 200), 1, cv2.LINE_AA)
    cv2.circle(img, c, int(R_px), (0, 165, 255), 1, cv2.LINE_AA)
    for u, v, w, h in boxes:
        cv2.rectangle(img, (int(u - w / 2), int(v - h / 2)), (int(u + w / 2), int(v + h / 2)), (255, 255, 0), 1)
    for u, v in true_uv:
        if np.isfinite(u) and np.isfinite(v):
            cv2.circle(img, (int(round(u)), int(round(v))), 6, (255, 255, 255), 1, cv2.LINE_AA)
    for u, v in found_uv:
        cv2.drawMarker(img, (int(round(u)), int(round(v))), (0, 255, 0), cv2.MARKER_CROSS, 12, 2)
    if len(found_uv):
        s = found_uv.mean(axis=0)
        cv2.circle(img, (int(round(s[0])), int(round(s[1]))), 5, (0, 255, 255), -1, cv2.LINE_AA)
    if v_track_cam is not None and np.all(np.isfinite(v_track_cam[:2])):
        tip = (int(c[0] + 600 * v_track_cam[0]), int(c[1] + 600 * v_track_cam[1]))  # 1 px per 1.7 mm/s
        cv2.arrowedLine(img, c, tip, (255, 0, 255), 2, cv2.LINE_AA, tipLength=0.25)
    label = f"t = {t:5.2f} s" + ("   HOLD (no detection)" if held else "")
    cv2.putText(img, label, (10, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return img


class VideoWriter:
    """An MP4 (mp4v) writer that opens on the first frame and refuses silently broken files."""

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self.fps = fps
        self._w = None

    def write(self, image: np.ndarray) -> None:
        if self._w is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            h, w = image.shape[:2]
            self._w = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._w.isOpened():
                raise RuntimeError(f"video: OpenCV cannot write {self.path} (mp4v codec missing?)")
        self._w.write(image)

    def close(self) -> None:
        if self._w is not None:
            self._w.release()
