"""``scopepilot quantize``: an int8 detector that finds what the float one finds, and clear errors."""

import re

import numpy as np
import pytest
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.vision import SYNTHETIC_MODEL, OnnxDetector
from scopepilot.vision.evaluation import evaluate_detector
from scopepilot.vision.synthetic import write_yolo_dataset

onnx = pytest.importorskip("onnx")


def _text(res):
    return " ".join(re.sub("[│╭╮╰╯─]", " ", res.output).split())  # rich boxes and wraps messages


@pytest.fixture(scope="module")
def quantized(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("q")
    data = write_yolo_dataset(tmp / "d", 48, 32, seed=42)  # seeds unseen in training
    out = tmp / "int8.onnx"
    res = CliRunner().invoke(app, ["quantize", str(SYNTHETIC_MODEL), "--calibration", str(data), "--frames", "48",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    return data, out


def test_int8_detector_scores_as_the_float_one(quantized):
    data, out = quantized
    float_det = OnnxDetector(SYNTHETIC_MODEL, conf=0.001, iou=0.7, agnostic=False, multi_label=True)
    int8_det = OnnxDetector(out, conf=0.001, iou=0.7, agnostic=False, multi_label=True)
    assert int8_det.input_hw == float_det.input_hw and list(int8_det.class_names) == list(float_det.class_names)
    m_float, m_int8 = evaluate_detector(float_det, data), evaluate_detector(int8_det, data)
    # measured: mAP50 0.920 float, 0.912 int8 (mAP50-95 0.586, 0.584)
    assert abs(m_int8.map50 - m_float.map50) <= 0.03 and m_int8.map50 >= 0.88
    assert abs(m_int8.map50_95 - m_float.map50_95) <= 0.05
    # the convolutions are int8 (a quarter of the float32 bytes), the box decoding is not
    model = onnx.load(str(out))
    ops = [n.op_type for n in model.graph.node]
    assert ops.count("QuantizeLinear") > 50
    assert out.stat().st_size < 0.6 * SYNTHETIC_MODEL.stat().st_size  # the float file stores float16 weights
    producers = {o: n for n in model.graph.node for o in n.output}
    softmax = next(n for n in model.graph.node if n.op_type == "Softmax")  # the DFL expectation
    assert producers[softmax.input[0]].op_type != "DequantizeLinear"
    meta = {p.key: p.value for p in model.metadata_props}
    assert "grasper" in meta["names"] and meta["quantization"].startswith("int8")


def test_int8_boxes_sit_where_the_float_boxes_sit(quantized):
    data, out = quantized
    import cv2

    from scopepilot.vision.evaluation import split_images

    float_det, int8_det = OnnxDetector(SYNTHETIC_MODEL), OnnxDetector(out)
    shifts = []
    for f in split_images(data, "val")[:16]:
        img = cv2.imread(str(f))
        a, b = float_det.detect(img), int8_det.detect(img)
        for d in a:
            if b:
                shifts.append(min(np.abs(np.subtract(d.xyxy, e.xyxy)).max() for e in b))
    assert len(shifts) >= 16
    assert np.median(shifts) <= 1.5  # pixels of a 640x480 frame (measured: 0.54, 90th percentile 1.6)


def test_restoring_float16_weights_is_exact(tmp_path):
    from scopepilot.vision.quantize import restore_fp32_weights

    model = onnx.load(str(SYNTHETIC_MODEL))  # float16-stored weights behind Cast nodes
    n_cast = sum(n.op_type == "Cast" for n in model.graph.node)
    restore_fp32_weights(model)
    assert sum(n.op_type == "Cast" for n in model.graph.node) < n_cast
    onnx.checker.check_model(model)
    onnx.save(model, str(tmp_path / "fp32.onnx"))
    x = np.random.default_rng(0).random((1, 3, *OnnxDetector(SYNTHETIC_MODEL).input_hw), dtype=np.float32)
    a, b = OnnxDetector(SYNTHETIC_MODEL).infer(x), OnnxDetector(tmp_path / "fp32.onnx").infer(x)
    np.testing.assert_array_equal(a, b)


def test_quantizing_twice_is_refused(quantized, tmp_path):
    _, int8 = quantized
    res = CliRunner().invoke(app, ["quantize", str(int8), "--calibration", str(tmp_path), "--out", str(tmp_path / "o.onnx")])
    assert res.exit_code == 2 and "already quantized" in _text(res)
    assert "MODEL" in _text(res)  # the argument at fault, not --calibration


def test_quantize_rejects_bad_inputs(tmp_path):
    runner = CliRunner()
    out = tmp_path / "o.onnx"

    def err(*args):
        res = runner.invoke(app, ["quantize", *map(str, args), "--out", str(out)])
        assert res.exit_code == 2, res.output
        assert not out.exists()
        return _text(res)

    assert "not found" in err(tmp_path / "none.onnx", "--calibration", tmp_path)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    assert "could not be loaded" in err(junk, "--calibration", tmp_path)
    msg = err(SYNTHETIC_MODEL, "--calibration", tmp_path / "none.yaml")
    assert "--calibration" in msg and "not found" in msg
    (tmp_path / "empty").mkdir()
    assert "no images" in err(SYNTHETIC_MODEL, "--calibration", tmp_path / "empty")
    bad = tmp_path / "bad.yaml"
    bad.write_text("val: images/val\n")
    assert "no 'train' split" in err(SYNTHETIC_MODEL, "--calibration", bad)
