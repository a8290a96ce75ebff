"""The annotated endoscope view of a vision run: r and R circles, detections, tips, tracking point, command."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scopepilot.camera.pinhole import PinholeCamera


def annotate(image: np.ndarray, camera: PinholeCamera, r_px: float, R_px: float, boxes: np.ndarray,
             found_uv: np.ndarray, true_uv: np.ndarray, v_track_cam: np.ndarray | None, t: float,
             held: bool, held_uv: np.ndarray | None = None) -> np.ndarray:
    """Draw the overlay on a copy of ``image`` (BGR).

    Cyan boxes: detections; green crosses: perceived tips; orange crosses: tips held from
    earlier frames (``held_uv``, see :mod:`scopepilot.vision.tip_tracks`); white rings: true
    tips; yellow dot: tracking point (mean of the perceived and held tips); magenta arrow: the
    lateral tracking command ``v_track`` in the image plane (camera x right, y down).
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
    held_uv = np.zeros((0, 2)) if held_uv is None else np.asarray(held_uv, float).reshape(-1, 2)
    for u, v in held_uv:
        cv2.drawMarker(img, (int(round(u)), int(round(v))), (0, 140, 255), cv2.MARKER_CROSS, 12, 2)
    seen = np.vstack([np.asarray(found_uv, float).reshape(-1, 2), held_uv])
    if len(seen):
        s = seen.mean(axis=0)
        cv2.circle(img, (int(round(s[0])), int(round(s[1]))), 5, (0, 255, 255), -1, cv2.LINE_AA)
    if v_track_cam is not None and np.all(np.isfinite(v_track_cam[:2])):
        tip = (int(c[0] + 600 * v_track_cam[0]), int(c[1] + 600 * v_track_cam[1]))  # 1 px per 1.7 mm/s
        cv2.arrowedLine(img, c, tip, (255, 0, 255), 2, cv2.LINE_AA, tipLength=0.25)
    label = f"t = {t:5.2f} s" + ("   HOLD (no detection)" if held else "")
    cv2.putText(img, label, (10, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return img


#: OpenCV codec per container: mp4v is what every player reads; VP8 in WebM plays in every browser
CODECS = {".mp4": "mp4v", ".webm": "VP80"}


class VideoWriter:
    """A video writer (codec from the suffix, see ``CODECS``) that opens on the first frame and
    refuses silently broken files."""

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        if self.path.suffix not in CODECS:
            raise ValueError(f"video: {self.path.name}: use a {' or '.join(CODECS)} file name")
        self.fps = fps
        self._w = None

    def write(self, image: np.ndarray) -> None:
        if self._w is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            h, w = image.shape[:2]
            self._w = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*CODECS[self.path.suffix]), self.fps, (w, h))
            if not self._w.isOpened():
                raise RuntimeError(f"video: OpenCV cannot write {self.path} ({CODECS[self.path.suffix]} codec missing?)")
        self._w.write(image)

    def close(self) -> None:
        if self._w is not None:
            self._w.release()


class EndoscopeRecorder:
    """A vision-loop frame hook (see :class:`~scopepilot.sim.vision_loop.VisionLoopSimulator`)
    that writes the annotated endoscope view to one or more videos (e.g. ``.mp4`` and ``.webm``).

    Parameters
    ----------
    camera : PinholeCamera
    r_px, R_px : float
        The space-vector law's circles (px).
    paths : list of path
    fps : float
        The camera rate (Hz): one video frame per rendered frame.
    """

    def __init__(self, camera: PinholeCamera, r_px: float, R_px: float, paths: list[Path], fps: float) -> None:
        self.camera, self.r_px, self.R_px = camera, r_px, R_px
        self.writers = [VideoWriter(p, fps) for p in paths]

    @property
    def paths(self) -> list[Path]:
        return [w.path for w in self.writers]

    def __call__(self, t, frame, perceived, tracked, true_uv, v_track_cam, held) -> None:
        # the tips as the controller gets them (duplicates merged, held ones added); boxes as detected
        img = annotate(frame.bgr, self.camera, self.r_px, self.R_px, perceived.boxes, tracked.found_uv, true_uv,
                       v_track_cam, t, held, held_uv=tracked.held_uv)
        for w in self.writers:
            w.write(img)

    def close(self) -> None:
        for w in self.writers:
            w.close()
