"""``--model real|rendered|synthetic|PATH``, and the real-trained default that falls back while it is missing."""

import shutil
from pathlib import Path

import cv2
import pytest
from typer.testing import CliRunner

import scopepilot.vision as vision
from scopepilot.cli import app
from scopepilot.clinical.sources import DefaultDetectorFactory
from scopepilot.vision.model_names import ModelNameError, resolve_model
from scopepilot.vision.synthetic import render_frame

runner = CliRunner()


def _text(res) -> str:
    return " ".join(res.output.split())


@pytest.fixture
def no_real_model(monkeypatch, tmp_path):
    """As now: the real-trained file is not installed."""
    monkeypatch.setattr(vision, "REAL_MODEL", tmp_path / "models" / "scopepilot-lite0-real.onnx")


@pytest.fixture
def real_model(monkeypatch, tmp_path) -> Path:
    """The file dropped in (the synthetic weights stand in for it)."""
    path = tmp_path / "models" / "scopepilot-lite0-real.onnx"
    path.parent.mkdir()
    shutil.copy(vision.SYNTHETIC_MODEL, path)
    monkeypatch.setattr(vision, "REAL_MODEL", path)
    return path


@pytest.fixture
def folder(tmp_path) -> Path:
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    cv2.imwrite(str(imgs / "000.png"), render_frame(5_100_000).image)
    return imgs


def test_names_resolve_to_the_shipped_files_and_anything_else_is_a_path(real_model):
    assert resolve_model("rendered").path == vision.SHIPPED_MODEL
    assert resolve_model("synthetic").path == vision.SYNTHETIC_MODEL
    assert resolve_model("real") == resolve_model(None) and resolve_model(None).path == real_model
    assert resolve_model(None).fallback is None
    assert resolve_model("my/real.onnx").path == Path("my/real.onnx") and resolve_model("./real").name is None
    assert resolve_model(None, default="rendered").path == vision.SHIPPED_MODEL


def test_the_default_falls_back_to_the_rendered_model_while_the_real_one_is_missing(no_real_model):
    choice = resolve_model(None)
    assert choice.path == vision.SHIPPED_MODEL and choice.name == "rendered"
    assert "scopepilot-lite0-real.onnx is not installed" in choice.fallback and "\n" not in choice.fallback
    with pytest.raises(ModelNameError, match="'real' detector .* is not installed"):
        resolve_model("real")  # asked for by name: never silently another model


def test_track_warns_once_and_runs_the_rendered_model_without_the_real_one(no_real_model, folder, tmp_path):
    res = runner.invoke(app, ["track", str(folder), "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 0, res.output
    assert _text(res).count("is not installed") == 1 and "--model rendered" in _text(res)
    res = runner.invoke(app, ["track", str(folder), "--model", "real", "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 2 and "--model: the 'real' detector" in _text(res)


def test_track_defaults_to_the_real_model_once_installed(real_model, folder, tmp_path):
    res = runner.invoke(app, ["track", str(folder), "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 0 and "not installed" not in _text(res), res.output
    res = runner.invoke(app, ["track", str(folder), "--csv", str(real_model)])  # the default model is an input
    assert res.exit_code == 2 and "destroy the input" in _text(res)


def test_stats_on_video_defaults_to_the_real_model(real_model):
    factory = DefaultDetectorFactory(None)
    assert factory._model_identity().startswith("scopepilot-lite0-real.onnx:")
    assert factory.fallback() is None
    assert DefaultDetectorFactory(str(vision.SHIPPED_MODEL)).cache_key() != factory.cache_key()


def test_stats_on_video_falls_back_with_the_reason(no_real_model):
    factory = DefaultDetectorFactory(None)
    assert factory._model_identity().startswith("scopepilot-nano.onnx:")
    assert "is not installed" in factory.fallback()
    assert DefaultDetectorFactory(str(vision.SHIPPED_MODEL)).fallback() is None  # a file given: no fallback


def test_finding_videos_warns_once_about_the_fallback(no_real_model, monkeypatch, tmp_path, capsys):
    import numpy as np

    import scopepilot.vision.model_names as names
    from scopepilot.clinical.sources import video

    monkeypatch.setattr(names, "_WARNED", set())
    clip = tmp_path / "clips" / "a.mp4"
    clip.parent.mkdir()
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), 5, (64, 48))
    writer.write(np.zeros((48, 64, 3), np.uint8))
    writer.release()
    video.discover(clip.parent, DefaultDetectorFactory(None))
    video.discover(clip.parent, None)
    assert capsys.readouterr().err.count("scopepilot-lite0-real.onnx is not installed") == 1
    video.discover(clip.parent, DefaultDetectorFactory(str(vision.SHIPPED_MODEL)))
    assert capsys.readouterr().err == ""


def test_stats_and_detect_eval_take_model_names(no_real_model, tmp_path):
    res = runner.invoke(app, ["stats", str(tmp_path), "--out", str(tmp_path / "o"), "--model", "real"])
    assert res.exit_code == 2 and "--model: the 'real' detector" in _text(res)
    data = tmp_path / "data.yaml"
    data.write_text("path: .\nval: images\nnames: [grasper, scissors]\n")
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--model", "real"])
    assert res.exit_code == 2 and "--model: the 'real' detector" in _text(res)
