"""``scopepilot average``: the mean of checkpoints, the same network out, clear errors for the wrong inputs."""

import re

import numpy as np
import pytest
from typer.testing import CliRunner

from scopepilot.cli import app

torch = pytest.importorskip("torch")
pytest.importorskip("ultralytics")


def _checkpoint(path, seed, nc=2, names=("grasper", "scissors")):
    """A finished Ultralytics checkpoint of scopepilot-nano with random weights (no training needed)."""
    from ultralytics.nn.tasks import DetectionModel

    from scopepilot.vision.ultralytics_detector import resolve_model_config

    torch.manual_seed(seed)
    net = DetectionModel(str(resolve_model_config("scopepilot-nano")), nc=nc, verbose=False)
    for m in net.modules():  # BatchNorm statistics are averaged too: make them differ between files
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-1, 1)
            m.running_var.uniform_(0.5, 2)
    net.names = dict(enumerate(names))
    torch.save({"model": net.half(), "ema": None, "train_args": {}}, path)
    return path


def _state(path):
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    return {k: v.float() for k, v in ckpt["model"].state_dict().items()}


def test_average_is_the_mean_of_every_weight_and_statistic(tmp_path):
    a, b, c = (_checkpoint(tmp_path / f"{n}.pt", s) for n, s in (("a", 1), ("b", 2), ("c", 3)))
    res = CliRunner().invoke(app, ["average", str(a), str(b), str(c), "--out", str(tmp_path / "soup.pt")])
    assert res.exit_code == 0, res.output
    sa, sb, sc, soup = (_state(p) for p in (a, b, c, tmp_path / "soup.pt"))
    assert set(soup) == set(sa)
    floats = [k for k in sa if sa[k].is_floating_point()]
    assert any("running_mean" in k for k in floats) and any(k.endswith("conv.weight") for k in floats)
    for k in floats:
        mean = (sa[k] + sb[k] + sc[k]) / 3
        # stored as float16, as Ultralytics stores weights: within half a float16 step
        assert torch.allclose(soup[k], mean, rtol=1e-3, atol=1e-4), k
    assert not torch.allclose(soup["model.0.conv.weight"], sa["model.0.conv.weight"], atol=1e-3)


def test_a_checkpoint_averaged_with_itself_exports_the_same_detector(tmp_path):
    from scopepilot.vision.onnx_detector import OnnxDetector
    from scopepilot.vision.ultralytics_detector import average_checkpoints, export_onnx

    a = _checkpoint(tmp_path / "a.pt", 1)
    average_checkpoints([a, a], tmp_path / "aa.pt")
    export_onnx(a, (64, 96), tmp_path / "a.onnx")
    export_onnx(tmp_path / "aa.pt", (64, 96), tmp_path / "aa.onnx")  # the soup is a .pt export reads
    x = np.random.default_rng(0).random((1, 3, 64, 96), dtype=np.float32)
    det_a, det_aa = OnnxDetector(tmp_path / "a.onnx"), OnnxDetector(tmp_path / "aa.onnx")
    out_a, out_aa = det_a.infer(x), det_aa.infer(x)
    assert list(det_aa.class_names) == ["grasper", "scissors"]
    np.testing.assert_allclose(out_aa, out_a, rtol=0, atol=1e-5)


def test_average_rejects_what_cannot_be_averaged(tmp_path):
    a = _checkpoint(tmp_path / "a.pt", 1)
    runner = CliRunner()

    def err(*args):
        res = runner.invoke(app, ["average", *map(str, args), "--out", str(tmp_path / "o.pt")])
        assert res.exit_code == 2, res.output
        assert not (tmp_path / "o.pt").exists()
        return " ".join(re.sub("[│╭╮╰╯─]", " ", res.output).split())  # rich boxes and wraps it

    assert "at least two" in err(a)
    assert "not found" in err(a, tmp_path / "none.pt")
    other = _checkpoint(tmp_path / "nc3.pt", 1, nc=3, names=("a", "b", "c"))
    assert "not the architecture" in err(a, other)
    renamed = _checkpoint(tmp_path / "renamed.pt", 2, names=("needle", "scissors"))
    assert "must be the same" in err(a, renamed)
    junk = tmp_path / "junk.pt"
    torch.save({"weights": [1, 2, 3]}, junk)
    assert "not an Ultralytics checkpoint" in err(a, junk)
    text = tmp_path / "download.pt"
    text.write_text("<html>404</html>")  # a failed download saved under the checkpoint's name
    assert "could not be read as a checkpoint" in err(a, text)
