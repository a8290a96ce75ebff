"""Real-optics augmentations: each effect does what it says, boxes stay, and training really uses them."""

import numpy as np
import pytest

from scopepilot.vision import real_optics
from scopepilot.vision.real_optics import RealOpticsConfig, RealOpticsTransform, augment

OFF = RealOpticsConfig(glints=0, smoke=0, blood=0, blur=0, colour=0, circular_border=0)


def _tissue(h=240, w=320):
    rng = np.random.default_rng(0)
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 2] = 150 + rng.integers(0, 40, (h, w))  # red tissue (BGR)
    img[..., 1] = 40
    img[..., 0] = 40
    return img


def _only(**on):
    return RealOpticsConfig(**{**OFF.__dict__, **on})


def test_glints_add_saturated_white_spots():
    img = _tissue()
    out = augment(img, np.random.default_rng(1), _only(glints=1.0))
    white = lambda x: np.mean(np.all(x > 240, axis=2))  # noqa: E731
    assert white(img) == 0 and 0.0005 < white(out) < 0.2


def test_the_circular_border_blacks_the_corners_and_keeps_the_centre():
    img = _tissue()
    out = augment(img, np.random.default_rng(2), _only(circular_border=1.0))
    assert out[0, 0].max() < 12 and out[-1, -1].max() < 12
    np.testing.assert_array_equal(out[120, 160], img[120, 160])


def test_smoke_lowers_contrast_and_blood_darkens():
    img = _tissue()
    smoke = augment(img, np.random.default_rng(3), _only(smoke=1.0))
    assert smoke.astype(float).std() < img.astype(float).std() and smoke.mean() > img.mean()
    blood = augment(img, np.random.default_rng(4), _only(blood=1.0))
    assert blood.mean() < img.mean()


def test_no_effect_is_the_identity_and_shapes_are_kept():
    img = _tissue()
    np.testing.assert_array_equal(augment(img, np.random.default_rng(5), OFF), img)
    out = augment(img, np.random.default_rng(6), RealOpticsConfig(1, 1, 1, 1, 1, 1))
    assert out.shape == img.shape and out.dtype == np.uint8


def test_the_transform_changes_the_image_only():
    labels = {"img": _tissue(), "cls": np.array([[0]]), "bboxes": np.array([[0.5, 0.5, 0.1, 0.1]])}
    before = labels["bboxes"].copy()
    out = RealOpticsTransform(RealOpticsConfig(1, 1, 1, 1, 1, 1), seed=0)(labels)
    np.testing.assert_array_equal(out["bboxes"], before)
    assert not np.array_equal(out["img"], _tissue())


class _Compose:
    def __init__(self, steps):
        self.transforms = steps


class _Dataset:
    """What install() touches of an Ultralytics training set: its pipeline and how it rebuilds it."""

    def __init__(self):
        self.transforms = self.build_transforms()

    def build_transforms(self, hyp=None):
        return _Compose(["mosaic", "hsv", "flip", "format"])


class _Loader:
    def __init__(self):
        self.dataset = _Dataset()
        self.resets = 0

    def reset(self):
        self.resets += 1


def test_install_puts_the_step_before_format_and_keeps_it_when_mosaic_closes():
    trainer = type("T", (), {})()
    trainer.train_loader = _Loader()
    real_optics.install(trainer)
    steps = trainer.train_loader.dataset.transforms.transforms
    assert isinstance(steps[-2], RealOpticsTransform) and steps[-1] == "format"
    rebuilt = trainer.train_loader.dataset.build_transforms({"mosaic": 0.0}).transforms  # close_mosaic does this
    assert isinstance(rebuilt[-2], RealOpticsTransform) and rebuilt[-1] == "format"


def test_weights_recovered_from_the_shipped_float_onnx_compute_what_it_computes(tmp_path):
    pytest.importorskip("ultralytics")
    import onnxruntime as ort
    import torch

    from scopepilot.vision import FLOAT_MODEL
    from scopepilot.vision.checkpoint_from_onnx import checkpoint_from_onnx
    from scopepilot.vision.ultralytics_detector import resolve_model_config

    pt = checkpoint_from_onnx(FLOAT_MODEL, resolve_model_config("scopepilot-nano"), tmp_path / "r.pt")
    net = torch.load(pt, map_location="cpu", weights_only=False)["model"].float().eval()
    assert dict(net.names) == {0: "grasper", 1: "scissors"}
    x = np.random.default_rng(0).random((1, 3, 384, 512)).astype(np.float32)
    with torch.no_grad():
        ours = net(torch.from_numpy(x))[0].numpy()
    sess = ort.InferenceSession(str(FLOAT_MODEL))
    theirs = sess.run(None, {sess.get_inputs()[0].name: x})[0]
    assert np.abs(ours[:, :4] - theirs[:, :4]).max() < 0.5  # box coordinates, px (float16 storage)
    assert np.abs(ours[:, 4:] - theirs[:, 4:]).max() < 1e-3  # class scores


def test_an_int8_file_is_refused(tmp_path):
    pytest.importorskip("ultralytics")
    from scopepilot.vision import SHIPPED_MODEL as DEFAULT_MODEL
    from scopepilot.vision.checkpoint_from_onnx import checkpoint_from_onnx
    from scopepilot.vision.ultralytics_detector import resolve_model_config

    with pytest.raises(ValueError, match="quantized"):
        checkpoint_from_onnx(DEFAULT_MODEL, resolve_model_config("scopepilot-nano"), tmp_path / "r.pt")
