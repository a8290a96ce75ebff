"""Perception: instrument-tip regions (YOLO), seed 000's Algorithm B and the Eq. 14 tracking point.

Entry points
------------
- :func:`load_detector` — the ONNX detector, the shipped model when no path is given.
- :class:`TipPipeline` — detector + Algorithm B + fusion for one frame.
"""

from __future__ import annotations

from pathlib import Path

from scopepilot.vision.algorithm_b import AlgorithmBConfig, TipEstimate, locate_tip
from scopepilot.vision.detection import Detection, Detector, FrameError
from scopepilot.vision.fusion import FusionConfig, TrackingPoint, fuse
from scopepilot.vision.onnx_detector import ModelLoadError, OnnxDetector
from scopepilot.vision.pipeline import FrameResult, PerceptionConfig, TipPipeline

#: The default detector, trained on rendered endoscope views (``vision/models/scopepilot-nano.md``).
SHIPPED_MODEL = Path(__file__).with_name("models") / "scopepilot-nano.onnx"
#: The same network trained on the synthetic generator (``vision/models/scopepilot-nano-synthetic.md``).
SYNTHETIC_MODEL = Path(__file__).with_name("models") / "scopepilot-nano-synthetic.onnx"
#: the shipped detector's weights exported at 256×320: ≈ 1.5× faster, a little less accurate (its card)
FAST_MODEL = Path(__file__).with_name("models") / "scopepilot-nano-256x320.onnx"
#: the same weights exported at 384×512: its best mAP50, at ≈ 1.5× the default's detector time
#: (too slow for `track`'s 30 frames/s on 2 cores; for offline video and evaluation)
ACCURATE_MODEL = Path(__file__).with_name("models") / "scopepilot-nano-384x512.onnx"


def load_detector(
    model_path: str | Path | None = None, conf: float = 0.25, iou: float = 0.7, threads: int = 2, spin: bool = False,
    agnostic: bool = True,
) -> OnnxDetector:
    """The ONNX Runtime tip detector.

    Parameters
    ----------
    model_path : path, optional
        An Ultralytics ONNX export; the shipped ``scopepilot-nano.onnx`` (trained on rendered
        endoscope views) when omitted.
    conf, iou : float
        Confidence and NMS IoU thresholds.
    threads : int
        ONNX Runtime intra-op threads. Use 1 per worker when running many processes.
    spin : bool
        Busy-waiting worker threads: faster on an idle CPU, much slower on a shared one
        (see :class:`OnnxDetector`).
    agnostic : bool
        Class-agnostic NMS: one box per tip (default); ``False`` = Ultralytics' class-wise NMS.

    Raises
    ------
    ModelLoadError
        When the file is missing or is not a YOLO detection export.
    """
    return OnnxDetector(SHIPPED_MODEL if model_path is None else model_path, conf=conf, iou=iou, threads=threads, spin=spin,
                        agnostic=agnostic)


__all__ = [
    "AlgorithmBConfig", "Detection", "Detector", "FrameError", "FrameResult", "FusionConfig", "ModelLoadError",
    "FAST_MODEL", "OnnxDetector", "PerceptionConfig", "SHIPPED_MODEL", "SYNTHETIC_MODEL", "TipEstimate", "TipPipeline", "TrackingPoint",
    "fuse", "load_detector", "locate_tip",
]
