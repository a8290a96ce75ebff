"""Settings a detector file carries for the perception that runs on its boxes.

Algorithm B's thresholds belong to the images a detector was trained for: the seed's fixed
luma range for its renders, Otsu on the ``metal`` channel for the rendered endoscope view,
the glint-rejecting setting fitted on real frames (:meth:`AlgorithmBConfig.real`) for the
real-trained detector. So the setting travels inside the ONNX file (metadata key
``scopepilot_algorithm_b``, JSON), written by ``scopepilot export --algorithm-b`` and read
by :class:`~scopepilot.vision.pipeline.TipPipeline` whenever the user's configuration gives
no ``perception.algorithm_b`` of its own.

The NMS IoU threshold belongs to the boxes too: real instruments rarely overlap, and a
detector trained on few real frames scatters near-duplicate boxes along a shaft, so the
real-trained file carries a lower one than Ultralytics' 0.7 (metadata key
``scopepilot_nms_iou``, written by ``scopepilot export --nms-iou``). An
:class:`~scopepilot.vision.onnx_detector.OnnxDetector` built without ``iou`` uses it.

So does the box score (metadata key ``scopepilot_score``, ``scopepilot export --score``):
``"max"``, the best class's score as Ultralytics ranks boxes, or ``"any"``, the chance that
the box holds some instrument, ``1 − Π_c (1 − p_c)``. The head's class scores are separate
sigmoids; a detector trained on few real frames that cannot tell a Bipolar from a Grasper
splits a real jaw's evidence between them, and the best one alone falls under the
confidence threshold although the box is surely an instrument. The tip pipeline asks only
"is there an instrument here", so the real-trained file carries ``"any"``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from scopepilot.vision.algorithm_b import AlgorithmBConfig

ALGORITHM_B_KEY = "scopepilot_algorithm_b"
NMS_IOU_KEY = "scopepilot_nms_iou"
#: the NMS IoU of a file that carries none (Ultralytics' default)
DEFAULT_NMS_IOU = 0.7
SCORE_KEY = "scopepilot_score"
#: how a box is scored from its class scores: the best class's, or P(any instrument)
SCORES = ("max", "any")
#: the score of a file that carries none (Ultralytics')
DEFAULT_SCORE = "max"

#: the named settings ``scopepilot export --algorithm-b`` writes
PRESETS = {"seed": AlgorithmBConfig, "rendered": AlgorithmBConfig.rendered, "real": AlgorithmBConfig.real}


def algorithm_b_of(metadata: Mapping[str, str]) -> AlgorithmBConfig | None:
    """The Algorithm B setting stored in a model's metadata, ``None`` when it has none."""
    raw = metadata.get(ALGORITHM_B_KEY)
    return None if raw is None else AlgorithmBConfig.model_validate_json(raw)


def detector_algorithm_b(detector: object) -> AlgorithmBConfig | None:
    """The setting of a loaded :class:`~scopepilot.vision.onnx_detector.OnnxDetector` (other detectors: ``None``)."""
    return algorithm_b_of(getattr(detector, "_meta", None) or {})


def write_algorithm_b(model_path: str | Path, config: AlgorithmBConfig) -> None:
    """Store ``config`` in an ONNX file's metadata, in place; every other entry is kept (needs ``onnx``)."""
    write_metadata_entry(model_path, ALGORITHM_B_KEY, config.model_dump_json())


def check_nms_iou(value: object, where: str) -> float:
    """``value`` as an NMS IoU threshold in (0, 1]; anything else is a ValueError naming ``where``."""
    try:
        iou = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        iou = float("nan")
    if not 0.0 < iou <= 1.0:  # also false for NaN
        raise ValueError(f"{where}: the NMS IoU must be a number in (0, 1], got {value!r}")
    return iou


def nms_iou_of(metadata: Mapping[str, str]) -> float | None:
    """The NMS IoU stored in a model's metadata, ``None`` when it has none.

    Raises
    ------
    ValueError
        When the stored value is not a number in (0, 1].
    """
    raw = metadata.get(NMS_IOU_KEY)
    return None if raw is None else check_nms_iou(raw, f"metadata {NMS_IOU_KEY}")


def detector_nms_iou(detector: object) -> float | None:
    """The NMS IoU a loaded detector's file carries (other detectors, or a file without one: ``None``)."""
    return nms_iou_of(getattr(detector, "_meta", None) or {})


def write_nms_iou(model_path: str | Path, iou: float) -> None:
    """Store the NMS IoU threshold in an ONNX file's metadata, in place (needs ``onnx``)."""
    write_metadata_entry(model_path, NMS_IOU_KEY, repr(check_nms_iou(iou, "nms iou")))


def check_score(value: object, where: str) -> str:
    """``value`` as a box score name (one of :data:`SCORES`); anything else is a ValueError naming ``where``."""
    if value not in SCORES:
        raise ValueError(f"{where}: the box score must be one of {', '.join(SCORES)}, got {value!r}")
    return str(value)


def score_of(metadata: Mapping[str, str]) -> str | None:
    """The box score stored in a model's metadata, ``None`` when it has none.

    Raises
    ------
    ValueError
        When the stored value is not one of :data:`SCORES`.
    """
    raw = metadata.get(SCORE_KEY)
    return None if raw is None else check_score(raw, f"metadata {SCORE_KEY}")


def detector_score(detector: object) -> str | None:
    """The box score a loaded detector's file carries (other detectors, or a file without one: ``None``)."""
    return score_of(getattr(detector, "_meta", None) or {})


def write_score(model_path: str | Path, score: str) -> None:
    """Store the box score in an ONNX file's metadata, in place (needs ``onnx``)."""
    write_metadata_entry(model_path, SCORE_KEY, check_score(score, "box score"))


def write_metadata_entry(model_path: str | Path, key: str, value: str) -> None:
    """Set one metadata entry of an ONNX file in place, keeping every other entry."""
    import onnx

    model = onnx.load(str(model_path))
    kept = [(p.key, p.value) for p in model.metadata_props if p.key != key]
    del model.metadata_props[:]
    for k, v in [*kept, (key, value)]:
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(model_path))
