"""The model and data commands never overwrite an input and refuse a bad output in one line (issue 20).

`train`, `export`, `average`, `quantize`, `make-tip-data`, `dataset render` and `detect-eval`:
an output that is an input, a folder where a file is wanted (or the reverse), or a path under
a file is refused before any work, as one ``error:`` line naming the option.
"""

import pytest
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.vision import SYNTHETIC_MODEL

runner = CliRunner()
WEIGHTS = b"not really torch weights, but never read: the output is refused first"


def _one_error_line(res, starts):
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {starts}"), res.stderr
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return lines[0]


def test_export_refuses_to_overwrite_its_weights(tmp_path):
    pt = tmp_path / "best.pt"
    pt.write_bytes(WEIGHTS)
    res = runner.invoke(app, ["export", str(pt), "--imgsz", "320", "--out", str(pt)])
    assert "destroy the input" in _one_error_line(res, "--out")
    assert pt.read_bytes() == WEIGHTS


@pytest.mark.parametrize("command", ["export", "average"])
def test_a_folder_or_a_path_under_a_file_as_out_is_one_line(tmp_path, command):
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    a.write_bytes(WEIGHTS)
    b.write_bytes(WEIGHTS)
    head = ["export", str(a), "--imgsz", "320"] if command == "export" else ["average", str(a), str(b)]
    assert "is a folder" in _one_error_line(runner.invoke(app, [*head, "--out", str(tmp_path)]), "--out")
    res = runner.invoke(app, [*head, "--out", str(a / "x.onnx")])
    assert "which is a file" in _one_error_line(res, "--out")


def test_average_refuses_to_overwrite_one_of_its_checkpoints(tmp_path):
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    a.write_bytes(WEIGHTS)
    b.write_bytes(WEIGHTS + b"2")
    res = runner.invoke(app, ["average", str(a), str(b), "--out", str(b)])
    assert "destroy the input" in _one_error_line(res, "--out")
    assert b.read_bytes() == WEIGHTS + b"2"


def test_quantize_refuses_to_overwrite_its_model_or_calibration(tmp_path):
    model = tmp_path / "m.onnx"
    model.write_bytes(SYNTHETIC_MODEL.read_bytes())
    data = tmp_path / "data.yaml"
    data.write_text("train: images/train\nnames: {0: grasper}\n")
    for target in (model, data):
        res = runner.invoke(app, ["quantize", str(model), "--calibration", str(data), "--out", str(target)])
        assert "destroy the input" in _one_error_line(res, "--out")
    assert model.read_bytes() == SYNTHETIC_MODEL.read_bytes()
    assert data.read_text().startswith("train: images/train")


def test_a_failed_quantization_leaves_an_earlier_output_intact(tmp_path):
    out = tmp_path / "q.onnx"
    out.write_bytes(b"an earlier int8 model")
    res = runner.invoke(app, ["quantize", str(SYNTHETIC_MODEL), "--calibration", str(tmp_path / "none.yaml"),
                              "--out", str(out)])
    assert "not found" in _one_error_line(res, "--calibration")
    assert out.read_bytes() == b"an earlier int8 model"
    assert [p.name for p in tmp_path.iterdir()] == ["q.onnx"]  # no temporary file left


def test_train_refuses_a_run_folder_that_holds_the_weights_it_continues_from(tmp_path):
    run = tmp_path / "run"
    (run / "weights").mkdir(parents=True)
    best = run / "weights" / "best.pt"
    best.write_bytes(WEIGHTS)
    data = tmp_path / "data.yaml"
    data.write_text("train: images\nval: images\nnames: {0: grasper}\n")
    res = runner.invoke(app, ["train", "--data", str(data), "--model", str(best), "--out", str(run)])
    assert "which training would overwrite" in _one_error_line(res, "--out")
    assert best.read_bytes() == WEIGHTS


@pytest.mark.parametrize("command", ["train", "make-tip-data"])
def test_a_file_as_run_or_data_folder_is_one_line(tmp_path, command):
    data = tmp_path / "data.yaml"
    data.write_text("train: images\nval: images\nnames: {0: grasper}\n")
    head = ["train", "--data", str(data)] if command == "train" else ["make-tip-data"]
    res = runner.invoke(app, [*head, "--out", str(data)])
    _one_error_line(res, "--out")
    assert data.read_text().startswith("train: images")


def test_train_options_are_named_and_brackets_survive(tmp_path):
    res = runner.invoke(app, ["train", "--data", str(tmp_path / "[none].yaml")])
    assert "[none].yaml" in _one_error_line(res, "--data")
    data = tmp_path / "data.yaml"
    data.write_text("train: images\n")
    res = runner.invoke(app, ["train", "--data", str(data), "--export-imgsz", "100,50"])
    assert "multiples of 32" in _one_error_line(res, "--export-imgsz")
    res = runner.invoke(app, ["train", "--data", str(data), "--model", str(tmp_path / "[m].yaml")])
    assert "[m].yaml" in _one_error_line(res, "--model")


@pytest.mark.parametrize("content, words", [
    (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "not a text file"),
    (b"train: [a\n", "not valid YAML"),
    (b"- a\n- b\n", "must be a YAML mapping"),
])
def test_detect_eval_names_a_malformed_data_file(tmp_path, content, words):
    data = tmp_path / "data.yaml"
    data.write_bytes(content)
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--model", str(SYNTHETIC_MODEL)])
    assert words in _one_error_line(res, f"--data {data}")


def test_dataset_render_refuses_a_file_as_out_before_rendering(tmp_path):
    pytest.importorskip("mujoco")
    blocker = tmp_path / "[data]"
    blocker.write_text("a file")
    res = runner.invoke(app, ["dataset", "render", "--frames", "1", "--out", str(blocker)])
    assert "[data] is a file" in _one_error_line(res, "--out")
    assert blocker.read_text() == "a file"
