"""The ONNX Runtime backend: decoding against Ultralytics, accuracy on generated frames, bad models."""

import pickle

import numpy as np
import pytest

from scopepilot.vision import FrameError, ModelLoadError, OnnxDetector, load_detector
from scopepilot.vision.onnx_detector import letterbox


def _iou(a, b):
    ax1, ay1, ax2, ay2 = a
    bx1, by1, bx2, by2 = b
    iw = max(0.0, min(ax2, bx2) - max(ax1, bx1))
    ih = max(0.0, min(ay2, by2) - max(ay1, by1))
    inter = iw * ih
    return inter / ((ax2 - ax1) * (ay2 - ay1) + (bx2 - bx1) * (by2 - by1) - inter)


def test_letterbox_geometry_matches_ultralytics_rule():
    img = np.zeros((480, 640, 3), np.uint8)
    out, gain, pad = letterbox(img, (256, 320))
    assert out.shape == (256, 320, 3) and gain == (0.5, 0.5) and pad == (0.0, 8.0)
    out, gain, pad = letterbox(np.zeros((1080, 1920, 3), np.uint8), (320, 320))
    assert out.shape == (320, 320, 3) and pad == (0.0, 70.0)
    assert out[0, 0].tolist() == [114, 114, 114]  # grey padding as in training


@pytest.mark.parametrize("agnostic", [False, True])
def test_decoder_matches_ultralytics_predictions(synthetic_model, frames, agnostic):
    ul = pytest.importorskip("ultralytics")
    det = load_detector(synthetic_model, conf=0.25, iou=0.7, agnostic=agnostic)
    ref = ul.YOLO(str(synthetic_model), task="detect")
    n_boxes = 0
    for f in frames:
        ours = det.detect(f.image)
        r = ref.predict(f.image, imgsz=list(det.input_hw), conf=0.25, iou=0.7, agnostic_nms=agnostic,
                        device="cpu", verbose=False)[0]
        theirs = r.boxes.xyxy.numpy()
        assert len(ours) == len(theirs)
        order = np.argsort(-r.boxes.conf.numpy())
        for d, k in zip(ours, order):
            assert np.max(np.abs(np.array(d.xyxy) - theirs[k])) <= 1.0
            assert d.class_id == int(r.boxes.cls[k])
            assert d.confidence == pytest.approx(float(r.boxes.conf[k]), abs=1e-3)
        n_boxes += len(ours)
    assert n_boxes >= len(frames)  # the comparison saw real detections


def test_synthetic_model_finds_generated_tips(synthetic_model, frames):
    det = load_detector(synthetic_model)
    assert list(det.class_names) == ["grasper", "scissors"]
    hits = total = 0
    for f in frames:
        found = det.detect(f.image)
        for t in f.instruments:
            total += 1
            x1, y1 = t.box[0] - t.box[2] / 2, t.box[1] - t.box[3] / 2
            truth = (x1, y1, x1 + t.box[2], y1 + t.box[3])
            hits += any(_iou(d.xyxy, truth) > 0.5 and d.class_id == t.class_id for d in found)
    assert hits / total >= 0.8


def test_detector_is_picklable_for_worker_processes(synthetic_model, frames):
    det = load_detector(synthetic_model)
    clone = pickle.loads(pickle.dumps(det))
    a, b = det.detect(frames[0].image), clone.detect(frames[0].image)
    assert [d.xyxy for d in a] == [d.xyxy for d in b]


def test_missing_and_wrong_model_files_give_clear_errors(tmp_path):
    with pytest.raises(ModelLoadError, match="not found"):
        OnnxDetector(tmp_path / "nope.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"this is not an onnx graph")
    with pytest.raises(ModelLoadError, match="could not be loaded"):
        OnnxDetector(bad)


def test_bad_frames_raise_frame_error(synthetic_model):
    det = load_detector(synthetic_model)
    for frame, msg in [(None, "None"), (np.zeros((0, 0, 3), np.uint8), "empty"),
                       (np.zeros((48, 64), np.uint8), "H×W×3"), (np.zeros((48, 64, 3), np.float32), "uint8")]:
        with pytest.raises(FrameError, match=msg):
            det.detect(frame)


def test_nan_outputs_are_dropped_not_turned_into_detections(synthetic_model):
    det = load_detector(synthetic_model)
    raw = np.zeros((6, 3), np.float32)
    raw[:, 0] = [100, 100, 20, 20, 0.9, 0.1]
    raw[:, 1] = [np.nan, 50, 20, 20, 0.95, 0.0]
    raw[:, 2] = [200, 120, 30, 30, 0.1, 0.8]
    out = det.decode(raw, (0.5, 0.5), (0.0, 8.0), (640, 480))
    assert [(d.class_id, round(d.u), round(d.v)) for d in out] == [(0, 200, 184), (1, 400, 224)]


@pytest.mark.parametrize("arch", ["yolo11n.yaml", "yolov5nu.yaml"])
def test_decoder_matches_ultralytics_on_yolo11_and_v5u_heads(arch, frames, tmp_path, monkeypatch):
    """Untrained networks from Ultralytics' own yamls (80 classes), class biases spread so that
    hundreds of candidates pass: the decoder must keep the same boxes as Ultralytics."""
    ul = pytest.importorskip("ultralytics")
    torch = pytest.importorskip("torch")
    monkeypatch.chdir(tmp_path)  # the export lands beside the model, here the working folder
    torch.manual_seed(0)
    model = ul.YOLO(arch)
    for branch in model.model.model[-1].cv3:
        bias = branch[-1].bias
        bias.data[:] = torch.linspace(-2, 9, bias.numel())
    path = model.export(format="onnx", imgsz=[256, 320], opset=17, dynamic=False, simplify=False, device="cpu")
    ref = ul.YOLO(path, task="detect")
    det = OnnxDetector(path, conf=0.5, iou=0.7, agnostic=False)
    assert len(det.class_names) == 80
    for f in frames[:2]:
        ours = det.detect(f.image)
        r = ref.predict(f.image, imgsz=[256, 320], conf=0.5, iou=0.7, device="cpu", verbose=False)[0]
        theirs = r.boxes.xyxy.numpy()[np.argsort(-r.boxes.conf.numpy(), kind="stable")]
        assert len(ours) == len(theirs) > 50
        assert np.max(np.abs(np.array([d.xyxy for d in ours]) - theirs)) <= 1.0


def test_multi_label_decoding_keeps_every_class_above_conf(synthetic_model):
    # Ultralytics' validator scores a box for each class that passes conf; one class per box
    # (the pipeline's decoding) drops the runner-up, which costs AP when the classes are close
    raw = np.zeros((6, 3), np.float32)
    raw[:4, 0], raw[4:, 0] = (100, 100, 20, 20), (0.6, 0.5)      # two close class scores
    raw[:4, 1], raw[4:, 1] = (300, 200, 20, 20), (0.1, 0.0005)   # runner-up below conf
    raw[:, 2] = np.nan                                           # NaN candidates are dropped
    decoded = {}
    for name, kw in (("multi", dict(agnostic=False, multi_label=True)), ("single", dict(agnostic=False)),
                     ("agnostic", dict(agnostic=True, multi_label=True))):
        det = OnnxDetector(synthetic_model, conf=0.001, **kw)
        decoded[name] = sorted((d.class_id, round(d.confidence, 4), round(d.xyxy[0])) for d in
                               det.decode(raw, (1.0, 1.0), (0.0, 0.0), (640, 480)))
    assert decoded["multi"] == [(0, 0.1, 290), (0, 0.6, 90), (1, 0.5, 90)]
    assert decoded["single"] == [(0, 0.1, 290), (0, 0.6, 90)]
    assert decoded["agnostic"] == decoded["single"]  # one box per place: the runner-up class is suppressed


def test_an_int8_model_warns_on_an_x86_cpu_without_vnni(monkeypatch):
    import warnings

    from scopepilot.vision import FLOAT_MODEL, SHIPPED_MODEL
    from scopepilot.vision import onnx_detector as od

    import pickle

    monkeypatch.setattr(od, "_x86_cpu_flags", lambda: frozenset({"sse4_2", "avx2", "fma"}))
    monkeypatch.setattr(od, "_WARNED_INT8", set())
    with pytest.warns(RuntimeWarning, match="no VNNI.*FLOAT_MODEL") as rec:
        det = od.OnnxDetector(SHIPPED_MODEL)  # the default is int8
    assert rec[0].filename == __file__  # it points at the line that loaded the model
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        od.OnnxDetector(SHIPPED_MODEL)  # once per file and process...
        pickle.loads(pickle.dumps(det))  # ...not again in each worker it is sent to
        monkeypatch.setattr(od, "_WARNED_INT8", set())
        od.OnnxDetector(FLOAT_MODEL)  # float: nothing to warn about
        monkeypatch.setattr(od, "_x86_cpu_flags", lambda: frozenset({"avx2", "avx512_vnni"}))
        od.OnnxDetector(SHIPPED_MODEL)
        monkeypatch.setattr(od, "_x86_cpu_flags", lambda: None)  # ARM, macOS: cannot tell, so silent
        od.OnnxDetector(SHIPPED_MODEL)
