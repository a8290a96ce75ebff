"""Synthetic surgical 'videos' for the clinical tests: bright discs at known positions.

``BlobDetectorFactory`` is a real detector for this data (threshold + contours +
centroid), not a mock: it finds the discs in the decoded (lossy MJPG) frames.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scopepilot.vision.detection import Detection

WIDTH, HEIGHT = 160, 120
RADIUS = 6


class BlobDetector:
    """Discs brighter than ``threshold``; class from the disc's colour (red → 'red', else 'white')."""

    def __init__(self, threshold: int = 128) -> None:
        self.threshold = threshold

    def detect(self, image_bgr: np.ndarray) -> list[Detection]:
        gray = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
        bright = (image_bgr.max(axis=2) > self.threshold).astype(np.uint8)
        contours, _ = cv2.findContours(bright, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        out = []
        for c in contours:
            m = cv2.moments(c)
            if m["m00"] < 10:
                continue
            u, v = m["m10"] / m["m00"], m["m01"] / m["m00"]
            b, g, r = image_bgr[int(round(v)), int(round(u))].astype(int)
            red = r > 128 and g < 100
            x, y, w, h = cv2.boundingRect(c)
            out.append(Detection(u, v, w, h, float(gray[int(v), int(u)]) / 255, int(red),
                                 "red" if red else "white"))
        return out


class FlakyBlobDetector(BlobDetector):
    """Raises on frame ``fail_at`` while the file ``marker`` exists (a crash half-way through a video)."""

    def __init__(self, marker: str | None, fail_at: int) -> None:
        super().__init__()
        self.marker, self.fail_at, self.seen = marker, fail_at, 0

    def detect(self, image_bgr):
        if self.marker and self.seen == self.fail_at and Path(self.marker).exists():
            raise RuntimeError(f"simulated crash at frame {self.seen}")
        self.seen += 1
        return super().detect(image_bgr)


class BlobDetectorFactory:
    """Picklable factory. With ``marker`` set, videos longer than ``fail_at`` frames fail
    while the marker file exists; the cache key ignores that, like a transient crash."""

    def __init__(self, marker: str | None = None, fail_at: int = 10**9) -> None:
        self.marker, self.fail_at = marker, fail_at

    def cache_key(self) -> str:
        return "blob-detector-v1"

    def __call__(self) -> BlobDetector:
        return FlakyBlobDetector(self.marker, self.fail_at)

#: the generated videos of the clinical tests and their frame counts (one in a subfolder)
VIDEO_LENGTHS = {"a.avi": 20, "b.avi": 30, "sub/c.avi": 40}


def blob_positions(n_frames: int, seed: int, width: int = WIDTH,
                   height: int = HEIGHT) -> list[list[tuple[float, float, str]]]:
    """Per frame 0..2 discs (u, v, colour), well inside the image and apart from each other."""
    rng = np.random.default_rng(seed)
    half = width // 2
    frames = []
    for _ in range(n_frames):
        k = int(rng.integers(0, 3))
        tips = []
        for j in range(k):
            u = float(rng.integers(15, half - 15) + half * j)  # separate halves: never overlap
            v = float(rng.integers(15, height - 15))
            tips.append((u, v, "red" if j == 1 else "white"))
        frames.append(tips)
    return frames


def write_video(path: Path, frames: list[list[tuple[float, float, str]]], width: int = WIDTH,
                height: int = HEIGHT) -> Path:
    """MJPG AVI with the discs drawn on a dark background."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (width, height))
    assert writer.isOpened()
    for tips in frames:
        img = np.full((height, width, 3), 30, np.uint8)
        for u, v, colour in tips:
            bgr = (40, 40, 255) if colour == "red" else (255, 255, 255)
            cv2.circle(img, (int(u), int(v)), RADIUS, bgr, -1)
        writer.write(img)
    writer.release()
    return path
