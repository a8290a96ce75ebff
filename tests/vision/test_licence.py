"""The training data's licence travels in the ONNX file and is announced once when such a model is loaded."""

import shutil

import onnx
import onnxruntime as ort
import pytest
from typer.testing import CliRunner

import scopepilot.vision.licence as licence
from scopepilot.cli import app
from scopepilot.vision import SHIPPED_MODEL, SYNTHETIC_MODEL, OnnxDetector, load_detector

TERMS = "CC BY-NC-SA 4.0 (non-commercial, share-alike): trained on m2cai16-tool frames"
runner = CliRunner()


def _metadata(path) -> dict[str, str]:
    return dict(ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map)


@pytest.fixture
def fresh_process(monkeypatch):
    """No licence announced yet, as in a new process."""
    monkeypatch.setattr(licence, "_ANNOUNCED", set())


@pytest.fixture
def licensed_model(tmp_path):
    """The synthetic model with a data licence added by the onnx package (not by scopepilot's writer)."""
    model = onnx.load(str(SYNTHETIC_MODEL))
    model.metadata_props.add(key="data_licence", value=TERMS)
    path = tmp_path / "licensed.onnx"
    onnx.save(model, str(path))
    return path


def _notices(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("notice:")]


def test_loading_a_licensed_model_prints_one_notice_naming_the_terms_and_the_alternative(
        fresh_process, licensed_model, capsys):
    load_detector(licensed_model)
    load_detector(licensed_model, conf=0.5)  # a second detector in the same process: no second notice
    [notice] = _notices(capsys.readouterr().err)
    assert TERMS in notice and "licensed.onnx" in notice
    assert "--model rendered" in notice and "MIT" in notice


def test_the_rendered_and_synthetic_models_load_without_a_notice(fresh_process, capsys):
    load_detector()
    load_detector(SHIPPED_MODEL)
    load_detector(SYNTHETIC_MODEL)
    assert _notices(capsys.readouterr().err) == []


def test_the_licence_is_read_from_the_detector_and_the_file(licensed_model):
    assert licence.detector_data_licence(OnnxDetector(licensed_model)) == TERMS
    assert licence.read_data_licence(licensed_model) == TERMS
    assert licence.read_data_licence(SYNTHETIC_MODEL) is None


def test_writing_the_licence_keeps_every_other_entry_and_replaces_an_old_one(tmp_path):
    path = tmp_path / "m.onnx"
    shutil.copy(SYNTHETIC_MODEL, path)
    before = _metadata(path)
    licence.write_data_licence(path, "old terms")
    licence.write_data_licence(path, f"  {TERMS}  ")
    after = _metadata(path)
    assert after == {**before, "data_licence": TERMS}
    assert list(OnnxDetector(path).class_names) == list(OnnxDetector(SYNTHETIC_MODEL).class_names)


@pytest.mark.parametrize("text", ["", "   ", "two\nlines", "tab\there"])
def test_a_licence_that_is_not_one_line_of_text_is_refused(text):
    with pytest.raises(ValueError, match="data licence"):
        licence.check_licence_text(text)


@pytest.fixture
def fake_export(monkeypatch):
    """``export_onnx`` without torch: the synthetic model stands in for the exported weights."""
    import scopepilot.vision.ultralytics_detector as ud

    monkeypatch.setattr(ud, "export_onnx", lambda weights, size, out: shutil.copy(SYNTHETIC_MODEL, out))


def test_export_writes_the_data_licence_into_the_metadata(fake_export, tmp_path):
    weights = tmp_path / "best.pt"
    weights.write_bytes(b"weights")
    out = tmp_path / "m.onnx"
    res = runner.invoke(app, ["export", str(weights), "--imgsz", "256,320", "--out", str(out), "--data-licence", TERMS])
    assert res.exit_code == 0, res.output
    assert _metadata(out)["data_licence"] == TERMS
    assert "data licence: " + TERMS in " ".join(res.output.split())
    res = runner.invoke(app, ["export", str(weights), "--imgsz", "256,320", "--out", str(tmp_path / "plain.onnx")])
    assert res.exit_code == 0 and "data_licence" not in _metadata(tmp_path / "plain.onnx")


def test_export_refuses_a_multi_line_licence_before_writing(fake_export, tmp_path):
    weights = tmp_path / "best.pt"
    weights.write_bytes(b"weights")
    out = tmp_path / "m.onnx"
    res = runner.invoke(app, ["export", str(weights), "--imgsz", "320", "--out", str(out), "--data-licence", "a\nb"])
    assert res.exit_code == 2 and "--data-licence: the data licence must be one line" in " ".join(res.output.split())
    assert not out.exists()
