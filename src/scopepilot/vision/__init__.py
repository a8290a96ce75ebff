"""Perception: instrument-tip regions (YOLO), seed 000's Algorithm B and the Eq. 14 tracking point.

Entry points
------------
- :func:`load_detector` — the ONNX detector, the render-trained model when no path is given.
- :class:`TipPipeline` — detector + Algorithm B + fusion for one frame.
- :func:`scopepilot.vision.model_names.resolve_model` — what ``--model real|rendered|synthetic|PATH``
  means; the commands that read real video (``track``, ``stats`` on video, ``real-demo``) default
  to :data:`REAL_MODEL`, the simulator's vision loop to :data:`SHIPPED_MODEL`.
"""

from __future__ import annotations

from pathlib import Path

from scopepilot.vision.algorithm_b import AlgorithmBConfig, TipEstimate, locate_tip
from scopepilot.vision.detection import Detection, Detector, FrameError
from scopepilot.vision.fusion import FusionConfig, TrackingPoint, fuse
from scopepilot.vision.onnx_detector import ModelLoadError, OnnxDetector
from scopepilot.vision.pipeline import FrameResult, PerceptionConfig, TipPipeline

#: The default detector, trained on rendered endoscope views (``vision/models/scopepilot-nano.md``):
#: 384×512 input, int8 (``scopepilot quantize``), as fast as a float 320×416 export on a CPU
#: with int8 dot-product instructions (VNNI, AMX) and as accurate as the float 384×512 one.
SHIPPED_MODEL = Path(__file__).with_name("models") / "scopepilot-nano.onnx"
#: The same network trained on the synthetic generator (``vision/models/scopepilot-nano-synthetic.md``).
SYNTHETIC_MODEL = Path(__file__).with_name("models") / "scopepilot-nano-synthetic.onnx"
#: the shipped weights at 320×416, int8: ≈ 0.7× the default's detector time, a little less accurate
FAST_MODEL = Path(__file__).with_name("models") / "scopepilot-nano-320x416-int8.onnx"
#: the shipped weights at 384×512 in float, the file the default is quantized from: the reference,
#: and the choice on an x86 CPU without VNNI, where ONNX Runtime's int8 kernels may saturate
FLOAT_MODEL = Path(__file__).with_name("models") / "scopepilot-nano-384x512-float.onnx"
#: The detector trained on real laparoscopic frames (m2cai16-tool-locations, ``vision/models/scopepilot-lite0-real.md``):
#: an ImageNet-pretrained EfficientNet-Lite0 backbone under the nano's head, 256×448 input, int8, classes Grasper,
#: Bipolar, Hook, Scissors, Clipper, Irrigator. The default of the commands that read real video; its weights carry
#: the training data's CC BY-NC-SA 4.0 terms (:mod:`scopepilot.vision.licence`). Until the file is installed those
#: commands fall back to SHIPPED_MODEL.
REAL_MODEL = Path(__file__).with_name("models") / "scopepilot-lite0-real.onnx"
#: the real-trained weights in float, the file REAL_MODEL is quantized from (reference; CPUs without VNNI)
REAL_FLOAT_MODEL = Path(__file__).with_name("models") / "scopepilot-lite0-real-float.onnx"
#: the real-trained default before it (scopepilot-nano fine-tuned from the render-trained weights; its card ``scopepilot-nano-real.md``), kept
#: for comparison (``benchmarks/bench_real.py`` times it beside the default; ``--model`` by path)
EARLIER_REAL_MODEL = Path(__file__).with_name("models") / "scopepilot-nano-real.onnx"


def load_detector(
    model_path: str | Path | None = None, conf: float = 0.25, iou: float | None = None, threads: int = 2,
    spin: bool = False,
    agnostic: bool = True,
    score: str | None = None,
) -> OnnxDetector:
    """The ONNX Runtime tip detector.

    A model whose metadata holds a ``data_licence`` (weights trained on data under their own
    terms, e.g. :data:`REAL_MODEL`) prints a one-line notice on stderr the first time one is
    loaded in the process (:func:`scopepilot.vision.licence.notice_once`).

    Parameters
    ----------
    model_path : path, optional
        An Ultralytics ONNX export; the shipped ``scopepilot-nano.onnx`` (trained on rendered
        endoscope views, :data:`SHIPPED_MODEL`) when omitted: the simulator's vision loop runs
        on renders. Commands that read real video resolve their default with
        :func:`scopepilot.vision.model_names.resolve_model` instead.
    conf : float
        Confidence threshold.
    iou : float, optional
        NMS IoU threshold; by default the one the file carries (0.5 for :data:`REAL_MODEL`),
        else 0.7.
    threads : int
        ONNX Runtime intra-op threads. Use 1 per worker when running many processes.
    spin : bool
        Busy-waiting worker threads: faster on an idle CPU, much slower on a shared one
        (see :class:`OnnxDetector`).
    agnostic : bool
        Class-agnostic NMS: one box per tip (default); ``False`` = Ultralytics' class-wise NMS.
    score : {"max", "any"}, optional
        A box's confidence: the best class's score, or the chance of any instrument; by
        default the one the file carries, else ``"max"`` (see :class:`OnnxDetector`).

    Raises
    ------
    ModelLoadError
        When the file is missing or is not a YOLO detection export.
    """
    from scopepilot.vision.licence import notice_once

    detector = OnnxDetector(SHIPPED_MODEL if model_path is None else model_path, conf=conf, iou=iou, threads=threads,
                            spin=spin, agnostic=agnostic, score=score)
    notice_once(detector)
    return detector


__all__ = [
    "AlgorithmBConfig", "Detection", "Detector", "EARLIER_REAL_MODEL", "FrameError", "FrameResult", "FusionConfig", "ModelLoadError",
    "FAST_MODEL", "FLOAT_MODEL", "OnnxDetector", "PerceptionConfig", "REAL_FLOAT_MODEL", "REAL_MODEL", "SHIPPED_MODEL", "SYNTHETIC_MODEL", "TipEstimate", "TipPipeline", "TrackingPoint",
    "fuse", "load_detector", "locate_tip",
]
