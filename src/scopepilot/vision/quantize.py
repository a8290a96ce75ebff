"""Static int8 quantization of an ONNX tip detector (ONNX Runtime, QDQ format).

Why: on a CPU with int8 dot-product instructions (AVX-512 VNNI, AVX-VNNI, AMX) ONNX Runtime
runs the quantized network 1.3–1.8× faster than float32, so a detector can take a
larger input in the same time. The shipped default is the 384×512 export quantized this
way: as fast as the float 320×416 export, as accurate as the float 384×512 one (its card).

What is quantized: every convolution of the backbone, neck and the head's box and class
branches (weights int8 per output channel, activations uint8 per tensor, ranges from
calibration frames: min–max). What stays float: the head's decoding (the DFL softmax and
expectation, the anchor arithmetic, the class sigmoid), where int8 steps would move box
edges by whole pixels and squash scores near the threshold.

Calibration frames pass through :meth:`OnnxDetector.preprocess`, the letterbox inference
uses, so the ranges are those the model will see. Needs the ``onnx`` package (the ``train``
extra); the quantized file itself runs on plain ``onnxruntime``.
"""

from __future__ import annotations

import random
import tempfile
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from scopepilot.vision.evaluation import split_images
from scopepilot.vision.onnx_detector import ModelLoadError, OnnxDetector
from scopepilot.vision.sources import IMAGE_SUFFIXES


def calibration_images(source: str | Path, frames: int, seed: int = 0) -> list[Path]:
    """``frames`` image paths drawn at random (by ``seed``) from a folder or an Ultralytics data.yaml's ``train`` split."""
    src = Path(source)
    if src.is_dir():
        images = sorted(p for p in src.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
        if not images:
            raise ValueError(f"no images found for calibration under '{src}'")
    elif src.is_file() and src.suffix in (".yaml", ".yml"):
        images = split_images(src, "train")
    else:
        raise FileNotFoundError(f"calibration data '{src}' not found; give an Ultralytics data.yaml or an image folder")
    random.Random(seed).shuffle(images)
    return images[:frames]


def restore_fp32_weights(model) -> None:  # noqa: ANN001  (an onnx.ModelProto)
    """Undo :func:`~scopepilot.vision.ultralytics_detector.store_weights_fp16` in place.

    The quantizer finds a convolution's weights only as an initializer of that node, not
    behind a Cast; float16 values convert to float32 exactly, so nothing is lost.
    """
    from onnx import TensorProto, numpy_helper  # noqa: PLC0415

    graph = model.graph
    halves = {i.name: i for i in graph.initializer if i.data_type == TensorProto.FLOAT16}
    casts = [n for n in graph.node if n.op_type == "Cast" and len(n.input) == 1 and n.input[0] in halves]
    if not casts:
        return
    restored = []
    for n in casts:
        arr = numpy_helper.to_array(halves[n.input[0]]).astype(np.float32)
        restored.append(numpy_helper.from_array(arr, name=n.output[0]))
    used = {n.input[0] for n in casts}
    keep = [i for i in graph.initializer if i.name not in used] + restored
    del graph.initializer[:]
    graph.initializer.extend(keep)
    nodes = [n for n in graph.node if n not in casts]
    del graph.node[:]
    graph.node.extend(nodes)


def head_decoding_nodes(model) -> list[str]:  # noqa: ANN001
    """Names of the Ultralytics Detect head's decoding nodes (kept in float).

    The head is the module whose nodes include ``…/dfl/…``; its ``cv*`` branches are the
    convolutions (quantized), everything else under its prefix decodes boxes and scores.
    """
    names = [n.name for n in model.graph.node]
    dfl = next((n for n in names if "/dfl/" in n), None)
    if dfl is None:
        raise ModelLoadError("no DFL node found: only Ultralytics Detect heads (YOLOv8 / YOLO11 layout) can be quantized here")
    prefix = dfl[: dfl.index("/dfl/") + 1]
    return [n for n in names if n.startswith(prefix) and not n.startswith(prefix + "cv")]


def quantize_int8(
    model_path: str | Path, calibration: str | Path, out_path: str | Path, frames: int = 128, seed: int = 0
) -> Path:
    """Quantize an ONNX detector export to int8 (QDQ), calibrated on training frames.

    Parameters
    ----------
    model_path : path
        A float ONNX export (``scopepilot export``; float16-stored weights are restored first).
    calibration : path
        An Ultralytics data.yaml (its ``train`` folders) or a folder of images.
    out_path : path
        The quantized ONNX file; class names and other metadata are kept.
    frames : int
        Calibration frames (min–max ranges; 128 suffice for the shipped detector, see its card).
    seed : int
        Which frames are drawn.
    """
    import onnx  # noqa: PLC0415
    from onnxruntime.quantization import (  # noqa: PLC0415
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process  # noqa: PLC0415

    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    detector = OnnxDetector(model_path)  # validates the file (ModelLoadError) and gives the letterbox
    model = onnx.load(str(model_path))
    meta = {p.key: p.value for p in model.metadata_props}
    if "quantization" in meta:
        raise ModelLoadError(f"model '{model_path}' is already quantized ({meta['quantization']}); quantize its float export")
    images = calibration_images(calibration, frames, seed)

    class _Frames(CalibrationDataReader):
        def __init__(self) -> None:
            self._it: Iterator[Path] = iter(images)

        def get_next(self) -> dict[str, np.ndarray] | None:
            for path in self._it:
                image = cv2.imread(str(path))
                if image is not None:
                    return {detector._input_name: detector.preprocess(image)[0]}
            return None

    with tempfile.TemporaryDirectory(prefix="scopepilot-quant-") as scratch:
        restore_fp32_weights(model)
        fp32 = Path(scratch) / "fp32.onnx"
        onnx.save(model, str(fp32))
        pre = Path(scratch) / "pre.onnx"
        quant_pre_process(str(fp32), str(pre))  # shape inference and graph folding, as ORT advises
        keep_float = head_decoding_nodes(onnx.load(str(pre)))
        quantize_static(
            str(pre), str(out_path), _Frames(), quant_format=QuantFormat.QDQ,
            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, per_channel=True,
            calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=keep_float,
        )
    out = onnx.load(str(out_path))
    have = {p.key for p in out.metadata_props}
    for k, v in meta.items():  # the class names, stride and size travel with the file
        if k not in have:
            out.metadata_props.add(key=k, value=v)
    out.metadata_props.add(key="quantization", value=f"int8 QDQ, per-channel weights, min-max on {len(images)} frames")
    onnx.save(out, str(out_path))
    return Path(out_path)
