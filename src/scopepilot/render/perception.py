"""Perception of rendered frames for the vision loop: the shipped detector pipeline, or a mask-based one.

Both turn one :class:`~scopepilot.render.renderer.RenderedFrame` into :class:`PerceivedTips`
(only what was detected, pixel coordinates).

- :class:`DetectorPerception` runs ``scopepilot.vision``'s detector + Algorithm B + fusion
  on the colour image alone — the real system.
- :class:`MaskPerception` segments the rendered tip regions (the jaws) and puts each tip at
  the centroid of its region, as Algorithm B's barycenter does on the colour image. It
  reads the renderer's segmentation image instead of a trained network, so it is a
  perception of the rendered picture (regions too small are missed; jaws cut by occlusion
  or by the image border pull the centroid), not a copy of the true tip positions. It lets
  the closed loop be tested without a trained model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from scopepilot.render.labels import region_box_and_centroid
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
    """Anything that maps a rendered frame to the tips it finds.

    ``needs_segmentation`` says whether it reads the frame's depth and segmentation (the
    vision loop then renders that pass for every frame) or the colour image alone.
    """

    name: str
    needs_segmentation: bool

    def __call__(self, frame: RenderedFrame) -> PerceivedTips: ...


class MaskPerception:
    """Tips from the rendered segmentation (see the module docstring).

    Parameters
    ----------
    min_pixels : int
        Smallest visible tip region (px) that counts as a detection.
    """

    name = "mask"
    needs_segmentation = True

    def __init__(self, min_pixels: int = 40) -> None:
        if min_pixels < 1:
            raise ValueError(f"mask perception: min_pixels must be ≥ 1, got {min_pixels}")
        self.min_pixels = min_pixels

    def __call__(self, frame: RenderedFrame) -> PerceivedTips:
        uvs, confs, boxes = [], [], []
        inst = frame.instrument
        for i in np.unique(inst[inst >= 0]):
            n, box, centroid = region_box_and_centroid((inst == i) & frame.tip_region)
            if n < self.min_pixels:
                continue
            uvs.append(centroid)
            confs.append(min(1.0, n / 400.0))
            boxes.append(box)
        return PerceivedTips(np.array(uvs, float).reshape(-1, 2), np.array(confs, float), np.array(boxes, float).reshape(-1, 4))


class DetectorPerception:
    """The shipped perception: ONNX detector → Algorithm B per ROI, on the colour image only.

    Parameters
    ----------
    model_path : path, optional
        An ONNX detector; ``scopepilot.vision``'s shipped model when omitted.
    algorithm_b : AlgorithmBConfig, optional
        Default :meth:`~scopepilot.vision.algorithm_b.AlgorithmBConfig.rendered` (Otsu on
        the darkest colour channel), the setting measured on the rendered view.

    Raises
    ------
    RuntimeError
        When ``scopepilot.vision`` (the perception pipeline) is not installed in this tree.
    """

    name = "detector"
    needs_segmentation = False  # the colour image only, as on a robot

    def __init__(self, model_path=None, algorithm_b=None) -> None:
        try:
            from scopepilot.vision import AlgorithmBConfig, PerceptionConfig, TipPipeline, load_detector
        except ImportError as err:  # the perception package arrives with its own merge
            raise RuntimeError("vision perception: scopepilot.vision has no detector pipeline in this checkout "
                               f"({err}); use perception='mask' or merge the perception branch") from None
        self.pipeline = TipPipeline(load_detector(model_path),
                                    PerceptionConfig(algorithm_b=algorithm_b or AlgorithmBConfig.rendered()))

    def __call__(self, frame: RenderedFrame) -> PerceivedTips:
        res = self.pipeline.process(frame.bgr)
        uv = np.array([[t.u, t.v] for t in res.tips], float).reshape(-1, 2)
        conf = np.array([t.detection.confidence for t in res.tips], float)
        boxes = np.array([[t.detection.u, t.detection.v, t.detection.w, t.detection.h] for t in res.tips],
                         float).reshape(-1, 4)
        return PerceivedTips(uv, conf, boxes)
