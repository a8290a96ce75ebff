"""A detector file carries its Algorithm B setting; the pipeline uses it unless the configuration gives one."""

import shutil

import pytest

from scopepilot.vision import SYNTHETIC_MODEL, AlgorithmBConfig, PerceptionConfig, TipPipeline, load_detector
from scopepilot.vision.model_settings import algorithm_b_of, write_algorithm_b


@pytest.fixture()
def real_style_model(tmp_path):
    pytest.importorskip("onnx")
    path = tmp_path / "m.onnx"
    shutil.copyfile(SYNTHETIC_MODEL, path)
    write_algorithm_b(path, AlgorithmBConfig.real())
    return path


def test_the_model_setting_is_used_when_the_configuration_gives_none(real_style_model):
    det = load_detector(real_style_model)
    assert TipPipeline(det).algorithm_b == AlgorithmBConfig.real()
    assert TipPipeline(det, PerceptionConfig()).algorithm_b == AlgorithmBConfig.real()
    own = AlgorithmBConfig(tr_min=90)
    assert TipPipeline(det, PerceptionConfig(algorithm_b=own)).algorithm_b == own  # the user's wins


def test_a_model_without_a_setting_runs_the_seeds():
    assert TipPipeline(load_detector(SYNTHETIC_MODEL)).algorithm_b == AlgorithmBConfig()
    assert algorithm_b_of({}) is None


def test_writing_keeps_the_other_metadata(real_style_model):
    import onnx

    keys = {p.key for p in onnx.load(str(real_style_model)).metadata_props}
    assert {"names", "stride", "scopepilot_algorithm_b"} <= keys
    write_algorithm_b(real_style_model, AlgorithmBConfig.rendered())  # replaced, not duplicated
    props = [p for p in onnx.load(str(real_style_model)).metadata_props if p.key == "scopepilot_algorithm_b"]
    assert len(props) == 1 and algorithm_b_of({p.key: p.value for p in props}) == AlgorithmBConfig.rendered()


def test_export_refuses_an_unknown_setting_name(tmp_path):
    from typer.testing import CliRunner

    from scopepilot.cli import app

    weights = tmp_path / "w.pt"
    weights.write_bytes(b"x")
    res = CliRunner().invoke(app, ["export", str(weights), "--imgsz", "320", "--out", str(tmp_path / "o.onnx"),
                                   "--algorithm-b", "shiny"])
    assert res.exit_code == 2 and "--algorithm-b: must be one of seed, rendered, real" in " ".join(res.output.split())
