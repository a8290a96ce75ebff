"""``scopepilot train`` builds from a yaml offline and exports an ONNX file the ONNX backend reads."""

import re

import pytest
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.vision import OnnxDetector
from scopepilot.vision.synthetic import write_yolo_dataset


def _text(res):
    """The output as one line of words: no Rich panel borders, no wrapping (which depends on the
    terminal width and on the length of the temporary paths in the messages)."""
    return " ".join(re.sub("[│╭╮╰╯─]", " ", res.output).split())


def test_train_one_tiny_epoch_exports_a_loadable_onnx(tmp_path):
    pytest.importorskip("ultralytics")
    data = write_yolo_dataset(tmp_path / "d", 8, 4, seed=3)
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["train", "--data", str(data), "--epochs", "1", "--imgsz", "64",
                                   "--export-imgsz", "64,96", "--batch", "4", "--workers", "0", "--out", str(out)])
    assert res.exit_code == 0, res.output
    det = OnnxDetector(out / "best.onnx")
    assert det.input_hw == (64, 96) and list(det.class_names) == ["grasper", "scissors"]
    assert "mAP50" in _text(res)
    import os

    import torch

    threads_before = torch.get_num_threads()
    # every core trains (Ultralytics alone would take one fewer: 1 of 2 on the CI machine)
    assert torch.get_num_threads() == os.cpu_count()
    # a .pt model continues from its weights: AdamW at the fine-tuning rate, no warm-up
    import yaml

    from scopepilot.vision.ultralytics_detector import FINETUNE_LR0

    first = yaml.safe_load((out / "args.yaml").read_text())
    assert first["optimizer"] == "auto" and first["warmup_epochs"] > 0
    assert first["flipud"] == 0.0 and first["fliplr"] == 0.5  # up-down flips only when asked
    res = CliRunner().invoke(app, ["train", "--data", str(data), "--model", str(out / "weights" / "best.pt"),
                                   "--epochs", "1", "--imgsz", "64", "--export-imgsz", "64,96", "--batch", "4",
                                   "--workers", "0", "--threads", "1", "--flipud", "0.5", "--save-epochs",
                                   "--out", str(tmp_path / "run2")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "run2" / "weights" / "epoch0.pt").is_file()  # --save-epochs keeps each epoch
    assert not list((out / "weights").glob("epoch*.pt"))  # ...and only then
    # an epoch file (its network under "ema", optimizer state beside it) averages with a finished
    # checkpoint (network under "model"): the soup is the mean of the two networks
    from scopepilot.vision.ultralytics_detector import average_checkpoints

    epoch0 = tmp_path / "run2" / "weights" / "epoch0.pt"
    average_checkpoints([out / "weights" / "best.pt", epoch0], tmp_path / "soup.pt")
    ck = [torch.load(p, weights_only=False) for p in (out / "weights" / "best.pt", epoch0, tmp_path / "soup.pt")]
    assert ck[1]["ema"] is not None and ck[2]["epoch"] == -1
    k = "model.0.conv.weight"
    a, b, m = ck[0]["model"].state_dict()[k].float(), ck[1]["ema"].state_dict()[k].float(), ck[2]["model"].state_dict()[k].float()
    assert not torch.allclose(a, b) and torch.allclose(m, (a + b) / 2, atol=2e-3)
    assert torch.get_num_threads() == 1
    torch.set_num_threads(threads_before)
    cont = yaml.safe_load((tmp_path / "run2" / "args.yaml").read_text())
    assert cont["optimizer"] == "AdamW" and cont["lr0"] == FINETUNE_LR0 and cont["warmup_epochs"] == 0
    assert cont["flipud"] == 0.5
    # ...and really starts from them (Ultralytics drops a .pt's weights unless pretrained is true)
    from ultralytics.nn.tasks import DetectionModel

    def flat(state):  # the convolution kernels (BatchNorm statistics move fast in any run)
        return torch.cat([v.float().ravel() for k, v in sorted(state.items()) if v.ndim == 4])

    def _net(run):
        ckpt = torch.load(run / "weights" / "best.pt", weights_only=False)
        return ckpt.get("ema") or ckpt["model"]  # a finished run keeps its EMA weights as "model"

    def weights(run):
        return flat(_net(run).state_dict())

    w1, w2 = weights(out), weights(tmp_path / "run2")
    torch.manual_seed(0)
    arch = _net(out).yaml
    fresh = flat(DetectionModel(arch, nc=2, verbose=False).state_dict())  # a random initialization
    # (measured: 0.76 when the weights are dropped and training restarts from scratch, 0.24 fine-tuned)
    assert torch.linalg.norm(w2 - w1) < 0.5 * torch.linalg.norm(fresh - w1)
    # an export beside the weights leaves an earlier export of the same weights alone
    # (Ultralytics writes x.pt -> x.onnx: exporting at a second size used to overwrite it)
    from scopepilot.vision.ultralytics_detector import export_onnx

    pt = tmp_path / "w.pt"
    pt.write_bytes((out / "weights" / "best.pt").read_bytes())
    export_onnx(pt, (64, 96), tmp_path / "w.onnx")
    res = CliRunner().invoke(app, ["export", str(pt), "--imgsz", "32,64", "--out", str(tmp_path / "w_small.onnx")])
    assert res.exit_code == 0, res.output
    assert "input 32x64" in _text(res)
    assert OnnxDetector(tmp_path / "w.onnx").input_hw == (64, 96)
    assert OnnxDetector(tmp_path / "w_small.onnx").input_hw == (32, 64)


def test_train_rejects_bad_arguments(tmp_path):
    res = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "none.yaml")])
    assert res.exit_code == 2 and "not found" in _text(res)
    data = write_yolo_dataset(tmp_path / "d", 1, 1)
    res = CliRunner().invoke(app, ["train", "--data", str(data), "--export-imgsz", "100,50"])
    assert res.exit_code == 2 and "multiples of 32" in _text(res)
    res = CliRunner().invoke(app, ["train", "--data", str(data), "--flipud", "1.5"])
    assert res.exit_code == 2 and "--flipud" in _text(res)
    res = CliRunner().invoke(app, ["export", str(tmp_path / "none.pt"), "--imgsz", "320", "--out", str(tmp_path / "x.onnx")])
    assert res.exit_code == 2 and "not a .pt weights file" in _text(res)
    res = CliRunner().invoke(app, ["export", str(data), "--imgsz", "320", "--out", str(tmp_path / "x.onnx")])
    assert res.exit_code == 2 and "not a .pt weights file" in _text(res)


def test_an_interrupted_run_resumes_to_its_last_epoch_with_its_own_settings(tmp_path):
    pytest.importorskip("ultralytics")
    import csv

    from scopepilot.vision.ultralytics_detector import train

    data = write_yolo_dataset(tmp_path / "d", 8, 4, seed=5)
    out = tmp_path / "run"

    def cut_off(epoch, epochs):
        if epoch == 1:  # the session ends after the first of three epochs (last.pt is saved by then)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(data, "scopepilot-nano", 3, 64, out, batch=4, workers=0, on_epoch=cut_off, real_optics=True)
    assert (out / "weights" / "last.pt").is_file()
    res = CliRunner().invoke(app, ["train", "--data", str(data), "--out", str(out), "--resume", "--epochs", "9"])
    assert res.exit_code == 0, _text(res)
    with open(out / "results.csv") as fh:
        epochs = [int(float(r["epoch"])) for r in csv.DictReader(fh)]
    assert epochs == [1, 2, 3]  # resumed at epoch 2 and kept the run's own 3 epochs, not --epochs 9
    assert (out / "best.onnx").is_file()


def test_resume_without_a_run_is_a_one_line_error(tmp_path):
    data = write_yolo_dataset(tmp_path / "d", 2, 1, seed=1)
    res = CliRunner().invoke(app, ["train", "--data", str(data), "--out", str(tmp_path / "none"), "--resume"])
    assert res.exit_code == 2 and "--resume: nothing to resume" in _text(res)
