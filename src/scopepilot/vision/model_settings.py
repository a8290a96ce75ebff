"""Settings a detector file carries for the perception that runs on its boxes.

Algorithm B's thresholds belong to the images a detector was trained for: the seed's fixed
luma range for its renders, Otsu on the ``metal`` channel for the rendered endoscope view,
the glint-rejecting setting fitted on real frames (:meth:`AlgorithmBConfig.real`) for the
real-trained detector. So the setting travels inside the ONNX file (metadata key
``scopepilot_algorithm_b``, JSON), written by ``scopepilot export --algorithm-b`` and read
by :class:`~scopepilot.vision.pipeline.TipPipeline` whenever the user's configuration gives
no ``perception.algorithm_b`` of its own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from scopepilot.vision.algorithm_b import AlgorithmBConfig

ALGORITHM_B_KEY = "scopepilot_algorithm_b"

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
    import onnx

    model = onnx.load(str(model_path))
    kept = [(p.key, p.value) for p in model.metadata_props if p.key != ALGORITHM_B_KEY]
    del model.metadata_props[:]
    for key, value in [*kept, (ALGORITHM_B_KEY, config.model_dump_json())]:
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, str(model_path))
