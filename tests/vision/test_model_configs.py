"""The shipped model yamls build offline and reproduce the seeds' head geometry."""

import pytest

from scopepilot.vision.ultralytics_detector import resolve_model_config


def _head_shapes(name, hw):
    torch = pytest.importorskip("torch")
    pytest.importorskip("ultralytics")
    from ultralytics.nn.tasks import DetectionModel

    m = DetectionModel(str(resolve_model_config(name)), verbose=False).eval()
    detect = m.model[-1]
    shapes = {}
    hooks = [m.model[i].register_forward_hook(lambda mod, inp, out, i=i: shapes.__setitem__(i, tuple(out.shape)))
             for i in detect.f]
    with torch.no_grad():
        out = m(torch.zeros(1, 3, *hw))
    for h in hooks:
        h.remove()
    return m, detect, [shapes[i] for i in detect.f], out


def test_table_ii_darknet53_has_three_heads_at_80x60_40x30_20x15():
    m, detect, shapes, _ = _head_shapes("yolov3-darknet53-tableii", (480, 640))
    assert detect.nc == 2 and m.stride.tolist() == [8, 16, 32]
    assert [(s[3], s[2]) for s in shapes] == [(80, 60), (40, 30), (20, 15)]  # (w, h) as Table II prints
    # Darknet-53: residual blocks 1, 2, 8, 8, 4 at 64, 128, 256, 512, 1024 channels
    reps = [m.model[i].__class__.__name__ for i in (2, 4, 6, 8, 10)]
    assert reps == ["Bottleneck"] * 5 or all(r in ("Bottleneck", "Sequential") for r in reps)
    counts = [len(m.model[i]) if m.model[i].__class__.__name__ == "Sequential" else 1 for i in (2, 4, 6, 8, 10)]
    assert counts == [1, 2, 8, 8, 4]
    block = m.model[2]  # Darknet residual: 1x1 halving the channels, then 3x3 back
    assert block.cv1.conv.kernel_size == (1, 1) and block.cv2.conv.kernel_size == (3, 3) and block.add
    assert block.cv1.conv.out_channels == 32 and block.cv2.conv.out_channels == 64


def test_appendix_d2_yolov5s_focus_csp_at_608():
    # a small forward keeps the test fast; the grids at 608 follow from the strides
    m, detect, shapes, _ = _head_shapes("yolov5s-appendix-d2", (64, 64))
    assert m.model[0].__class__.__name__ == "Focus"
    assert [m.model[i].__class__.__name__ for i in (2, 4, 6)] == ["BottleneckCSP"] * 3
    assert [608 // int(s) for s in m.stride] == [76, 38, 19] and [s[1] for s in shapes] == [128, 256, 512]


def test_nano_default_is_small():
    m, detect, shapes, out = _head_shapes("scopepilot-nano", (256, 320))
    assert sum(p.numel() for p in m.parameters()) < 3.5e6
    assert out[0].shape[1] == 4 + 2  # (1, 4 + C, N) as the ONNX decoder expects


def test_unknown_config_lists_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match="scopepilot-nano"):
        resolve_model_config("yolov99")
