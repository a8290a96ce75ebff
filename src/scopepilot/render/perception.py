"""Perception of rendered frames for the vision loop: the shipped detector pipeline, or a mask-based one.

Both turn one :class:`~scopepilot.render.renderer.RenderedFrame` into :class:`PerceivedTips`
(only what was detected, pixel coordinates).

- :class:`DetectorPerception` runs ``scopepilot.vision``'s detector + Algorithm B + fusion
  on the colour image alone — the real system.
- :class:`MaskPerception` segments the rendered tip regions (jaws and collar) and puts each
  tip at the far end of its region from the instrument's shaft. It reads the renderer's
  segmentation image instead of a trained network, so it is a perception of the rendered
  picture (blobs too small, or cut by occlusion, are missed or misplaced), not a copy of
  the true tip positions. It lets the closed loop be tested without a trained model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from scopepilot.render.renderer import RenderedFrame


@dataclass(frozen=True)
class PerceivedTips:
    """What perception reports for one frame (px); undetected tips are absent."""

    uv: np.ndarray  # (K, 2)
    confidence: np.ndarray  # (K,)
    boxes: np.ndarray  # (K, 4) u, v, w, h

    @property
    def count(self) -> int:
        return len(self.uv)


class Perception(Protocol):
    """Anything that maps a rendered frame to the tips it finds."""

    name: str

    def __call__(self, frame: RenderedFrame) -> PerceivedTips: ...


class MaskPerception:
    """Tips from the rendered segmentation (see the module docstring).

    Parameters
    ----------
    min_pixels : int
        Smallest tip region (px) that counts as a detection.
    end_fraction : float
        Share of the region's pixels, farthest from the shaft, averaged into the tip.
    """

    name = "mask"

    def __init__(self, min_pixels: int = 40, end_fraction: float = 0.05) -> None:
        if min_pixels < 1 or not 0.0 < end_fraction <= 1.0:
            raise ValueError("mask perception: min_pixels ≥ 1 and 0 < end_fraction ≤ 1")
        self.min_pixels = min_pixels
        self.end_fraction = end_fraction

    def __call__(self, frame: RenderedFrame) -> PerceivedTips:
        uvs, confs, boxes = [], [], []
        inst = frame.instrument
        for i in np.unique(inst[inst >= 0]):
            region = ((inst == i) & frame.tip_region).astype(np.uint8)
            n, lab, stats, _ = cv2.connectedComponentsWithStats(region, connectivity=8)
            if n < 2:
                continue
            big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            if stats[big, cv2.CC_STAT_AREA] < self.min_pixels:
                continue
            rows, cols = np.nonzero(lab == big)
            pts = np.column_stack([cols, rows]).astype(float)
            shaft = np.column_stack(np.nonzero((inst == i) & ~frame.tip_region)[::-1]).astype(float)
            centre = pts.mean(axis=0)
            if len(shaft):
                near = shaft[np.argsort(np.linalg.norm(shaft - centre, axis=1))[:200]]
                anchor = near.mean(axis=0)
            else:
                anchor = centre
            dist = np.linalg.norm(pts - anchor, axis=1)
            k = max(1, int(self.end_fraction * len(pts)))
            uvs.append(pts[np.argsort(dist)[-k:]].mean(axis=0))
            confs.append(min(1.0, len(pts) / 400.0))
            x, y, w, h = stats[big, :4]
            boxes.append((x + w / 2 - 0.5, y + h / 2 - 0.5, w, h))
        return PerceivedTips(np.array(uvs, float).reshape(-1, 2), np.array(confs, float), np.array(boxes, float).reshape(-1, 4))


class DetectorPerception:
    """The shipped perception: ONNX detector → Algorithm B per ROI, on the colour image only.

    Parameters
    ----------
    model_path : path, optional
        An ONNX detector; ``scopepilot.vision``'s shipped model when omitted.

    Raises
    ------
    RuntimeError
        When ``scopepilot.vision`` (the perception pipeline) is not installed in this tree.
    """

    name = "detector"

    def __init__(self, model_path=None) -> None:
        try:
            from scopepilot.vision import TipPipeline, load_detector
        except ImportError as err:  # the perception package arrives with its own merge
            raise RuntimeError("vision perception: scopepilot.vision has no detector pipeline in this checkout "
                               f"({err}); use perception='mask' or merge the perception branch") from None
        self.pipeline = TipPipeline(load_detector(model_path))

    def __call__(self, frame: RenderedFrame) -> PerceivedTips:
        res = self.pipeline.process(frame.bgr)
        uv = np.array([[t.u, t.v] for t in res.tips], float).reshape(-1, 2)
        conf = np.array([t.detection.confidence for t in res.tips], float)
        boxes = np.array([[t.detection.u, t.detection.v, t.detection.w, t.detection.h] for t in res.tips],
                         float).reshape(-1, 4)
        return PerceivedTips(uv, conf, boxes)
