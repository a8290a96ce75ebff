"""The pretrained backbone of scopepilot-lite0: ImageNet weights from the package, the strides the yaml expects."""

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("ultralytics")
pytest.importorskip("efficientnet_lite_pytorch")

from scopepilot.vision import pretrained_backbone as pb  # noqa: E402
from scopepilot.vision.ultralytics_detector import _ultralytics, resolve_model_config  # noqa: E402


def test_backbone_holds_the_packaged_imagenet_weights():
    net = pb.build()
    state = torch.load(pb.weights_file(), map_location="cpu", weights_only=True)
    stem = net[0]
    assert torch.equal(stem.conv.weight, state["_conv_stem.weight"])
    assert torch.equal(stem.bn.running_var, state["_bn0.running_var"])
    last = net[-1][-1]  # the one block of stage 7
    assert torch.equal(last._project_conv.weight, state["_blocks.15._project_conv.weight"])
    assert not torch.equal(pb.build(weights=None)[0].conv.weight, state["_conv_stem.weight"])


def test_stages_have_the_documented_channels_and_strides():
    net = pb.build().eval()
    x = torch.zeros(1, 3, 192, 320)
    shapes = []
    with torch.no_grad():
        for stage in net:
            x = stage(x)
            shapes.append(tuple(x.shape[1:]))
    stages = shapes[1:]
    assert [s[0] for s in stages] == list(pb.STAGE_CHANNELS)
    assert [192 // s[1] for s in stages] == list(pb.STAGE_STRIDES) == [320 // s[2] for s in stages]


def test_stem_scales_unit_range_to_the_checkpoint_input():
    # Ultralytics feeds [0, 1]; the TensorFlow checkpoint was trained on (x·255 − 127) / 128
    net = pb.build().eval()
    stem = net[0]
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        expected = stem.act(stem.bn(stem.conv((x * 255 - 127) / 128)))
        assert torch.allclose(stem(x), expected, atol=1e-5)


def test_lite0_yaml_builds_the_nano_head_on_strides_8_16_32():
    _ultralytics()  # registers the backbone with torchvision
    from ultralytics.nn.tasks import DetectionModel

    m = DetectionModel(str(resolve_model_config("scopepilot-lite0")), verbose=False).eval()
    assert m.stride.tolist() == [8, 16, 32] and m.model[-1].nc == 6
    with torch.no_grad():
        out = m(torch.zeros(1, 3, 192, 320))
    # (1, 4 + classes, anchors): the layout the ONNX decoder reads, 24·40 + 12·20 + 6·10 anchors
    assert tuple(out[0].shape) == (1, 4 + 6, 24 * 40 + 12 * 20 + 6 * 10)
