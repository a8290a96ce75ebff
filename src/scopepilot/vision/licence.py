"""The licence of a detector's training data, carried in the ONNX file and announced when it is loaded.

scopepilot's code is MIT. Weights trained on data under other terms inherit those terms: a
detector trained on the m2cai16-tool frames (CC BY-NC-SA 4.0, see
``../shared/data/m2cai16-tool-locations/README.md``) may be used for non-commercial research
only, and what is derived from it shares the same terms. The terms travel in the model file
itself, as the ONNX metadata entry ``data_licence`` (written by ``scopepilot export
--data-licence TEXT`` and kept by ``scopepilot quantize``), so that a copied file still says
so; :func:`notice_once` prints them, once per process, when such a file is loaded.

Examples
--------
>>> data_licence_of({"names": "{0: 'Grasper'}", "data_licence": "CC BY-NC-SA 4.0"})
'CC BY-NC-SA 4.0'
>>> data_licence_of({"names": "{0: 'tip'}"}) is None
True
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Mapping, TextIO

#: the ONNX metadata key holding the training data's licence
DATA_LICENCE_KEY = "data_licence"
#: what ``--data-licence`` should say for weights trained on m2cai16-tool-locations
M2CAI16_DATA_LICENCE = (
    "CC BY-NC-SA 4.0 (non-commercial, share-alike): trained on m2cai16-tool frames (Twinanda et al., "
    "M2CAI 2016, University of Strasbourg / CAMMA) with m2cai16-tool-locations boxes (Jin et al., WACV 2018)"
)
#: the frames' licence as the real-video pages state it
M2CAI16_FRAMES_LICENCE = (
    "CC BY-NC-SA 4.0: non-commercial research only, share-alike; frames of the m2cai16-tool videos "
    "(Twinanda et al., M2CAI 2016, University of Strasbourg / CAMMA), boxes of m2cai16-tool-locations "
    "(Jin et al., WACV 2018)"
)

# licences already announced in this process: the notice is for the person starting a command,
# not one line per detector a command builds (detect-eval builds three)
_ANNOUNCED: set[str] = set()


def check_licence_text(text: str) -> str:
    """``text`` stripped, when it can be metadata printed as one line.

    Raises
    ------
    ValueError
        For empty text or text holding a line break or another control character.
    """
    value = text.strip()
    if not value:
        raise ValueError("the data licence is empty; name the terms, e.g. 'CC BY-NC-SA 4.0 (m2cai16-tool)'")
    if any(ord(c) < 32 or ord(c) == 127 for c in value):
        raise ValueError("the data licence must be one line of text (no line break or control character)")
    return value


def data_licence_of(metadata: Mapping[str, str]) -> str | None:
    """The ``data_licence`` entry of an ONNX model's metadata, ``None`` when it has none (or an empty one)."""
    value = metadata.get(DATA_LICENCE_KEY, "").strip()
    return value or None


def detector_data_licence(detector: object) -> str | None:
    """The data licence an :class:`~scopepilot.vision.onnx_detector.OnnxDetector` was loaded with.

    Reads the metadata the detector already holds (no second ONNX Runtime session); a detector
    of another kind has none.
    """
    return data_licence_of(getattr(detector, "_meta", None) or {})


def notice_text(model_name: str, licence: str) -> str:
    """The one-line notice for a model trained on data under ``licence``."""
    return (f"notice: detector {model_name} was trained on data under their own terms, which its weights carry "
            f"(apart from scopepilot's MIT licence): {licence}. For a model free of them use --model rendered")


def notice_once(detector: object, stream: TextIO | None = None) -> bool:
    """Print the data-licence notice of ``detector`` on stderr, the first time per process.

    Returns
    -------
    bool
        Whether a notice was printed (``False`` for a model without a data licence, or one
        already announced).
    """
    licence = detector_data_licence(detector)
    if licence is None or licence in _ANNOUNCED:
        return False
    _ANNOUNCED.add(licence)
    name = Path(str(getattr(detector, "model_path", "model"))).name
    print(notice_text(name, licence), file=stream or sys.stderr, flush=True)
    return True


def read_data_licence(model_path: str | Path) -> str | None:
    """The data licence stored in an ONNX file, read with ONNX Runtime (no ``onnx`` package needed).

    Raises
    ------
    ModelLoadError
        When the file is missing or not an ONNX model.
    """
    from scopepilot.vision.onnx_detector import ModelLoadError

    import onnxruntime as ort

    path = Path(model_path)
    if not path.is_file():
        raise ModelLoadError(f"model file '{path}' not found")
    try:
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises several unrelated types for a bad file
        raise ModelLoadError(f"model file '{path}' could not be loaded by ONNX Runtime ({type(exc).__name__})") from exc
    return data_licence_of(session.get_modelmeta().custom_metadata_map)


def write_data_licence(model_path: str | Path, text: str) -> None:
    """Set the ``data_licence`` metadata of an ONNX file in place; every other entry is kept.

    Needs the ``onnx`` package (the 'train' extra, which ``scopepilot export`` needs anyway).

    Raises
    ------
    ValueError
        When ``text`` is not one line (:func:`check_licence_text`).
    ImportError
        When ``onnx`` is not installed.
    """
    from scopepilot.vision.model_settings import write_metadata_entry

    write_metadata_entry(model_path, DATA_LICENCE_KEY, check_licence_text(text))
