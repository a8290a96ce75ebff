"""``scopepilot track`` under hostile input (issue 20): outputs never overwrite inputs, kill leaves a
playable video, bad numbers and files are one-line errors naming the option, bracketed names survive."""

import csv
import math
import signal
import subprocess
import sys
import time

import cv2
import pytest
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.vision import SYNTHETIC_MODEL

SYN = str(SYNTHETIC_MODEL)
runner = CliRunner()


def _write_video(path, images, fps=30.0):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (640, 480))
    assert w.isOpened()
    for im in images:
        w.write(im)
    w.release()
    return path


def _video_frames(path):
    """Frames a player can decode from ``path`` (0 for a file without its index)."""
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.isOpened() and cap.read()[0]:
        n += 1
    cap.release()
    return n


def _csv_frames(path):
    with open(path, newline="") as fh:
        return {int(r["frame"]) for r in csv.DictReader(fh)}


def _one_error_line(res, option):
    """The single ``error: OPTION...`` line of a refused run (exit 2, no traceback, no pydantic dump)."""
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {option}"), res.stderr
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert "http" not in res.output and "Traceback" not in res.output
    return lines[0]


@pytest.fixture
def inputs(tmp_path, frames):
    """A 3-frame video, a 3-image folder, a config file and a copy of the model, in tmp_path."""
    video = _write_video(tmp_path / "v.mp4", [f.image for f in frames[:3]])
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i:03d}.png"), frames[i].image)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("tracks: {hold_s: 0.2}\n")
    model = tmp_path / "m.onnx"
    model.write_bytes(SYNTHETIC_MODEL.read_bytes())
    return {"video": video, "folder": folder, "config": cfg, "model": model}


def _snapshot(inputs):
    files = [p for p in inputs.values() if p.is_file()] + sorted(inputs["folder"].iterdir())
    return {p: p.read_bytes() for p in files}


@pytest.mark.parametrize("source, option, target", [
    ("video", "--out", "video"),               # `track v.mp4 --out v.mp4` destroyed the video
    ("video", "--csv", "video"),
    ("folder", "--csv", "imgs/001.png"),       # an image of the input folder
    ("video", "--csv", "config"),
    ("video", "--out", "config"),
    ("video", "--csv", "model"),
])
def test_an_output_that_is_an_input_is_refused_and_the_input_stays_intact(tmp_path, inputs, source, option, target):
    before = _snapshot(inputs)
    out = inputs[target] if target in inputs else tmp_path / target
    args = ["track", str(inputs[source]), "--model", str(inputs["model"]), "--config", str(inputs["config"]),
            option, str(out)]
    if option == "--out":
        args += ["--csv", str(tmp_path / "t.csv")]
    line = _one_error_line(runner.invoke(app, args), option)
    assert "destroy the input" in line
    assert _snapshot(inputs) == before
    assert not (tmp_path / "t.csv").exists()  # refused before any work


@pytest.mark.parametrize("out, words", [
    (".", "is a folder"),
    ("notes.txt", "not a video file name"),
    ("t.csv", "also the --csv file"),
    ("v.mp4/a.mp4", "which is a file"),
])
def test_an_unusable_video_output_is_refused_before_any_work(tmp_path, inputs, monkeypatch, out, words):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["track", str(inputs["video"]), "--model", SYN, "--csv", "t.csv", "--out", out])
    assert words in _one_error_line(res, "--out")
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0", "-5"])
def test_fps_must_be_finite_and_positive(tmp_path, inputs, value):
    tips = tmp_path / "t.csv"
    res = runner.invoke(app, ["track", str(inputs["folder"]), "--model", SYN, "--csv", str(tips), "--fps", value])
    _one_error_line(res, "--fps")
    assert not tips.exists()


def test_fps_sets_finite_times_on_an_image_folder(tmp_path, inputs):
    tips = tmp_path / "t.csv"
    res = runner.invoke(app, ["track", str(inputs["folder"]), "--model", SYN, "--csv", str(tips), "--fps", "10"])
    assert res.exit_code == 0, res.output
    with open(tips, newline="") as fh:
        times = sorted({float(r["time_s"]) for r in csv.DictReader(fh)})
    assert times == pytest.approx([0.0, 0.1, 0.2]) and all(math.isfinite(t) for t in times)


@pytest.mark.parametrize("value", ["0", "180", "200", "-10", "nan", "inf"])
def test_hfov_must_be_finite_between_0_and_180(tmp_path, inputs, value):
    tips = tmp_path / "t.csv"
    res = runner.invoke(app, ["track", str(inputs["video"]), "--model", SYN, "--csv", str(tips), "--hfov", value])
    assert "between 0 and 180" in _one_error_line(res, "--hfov")
    assert not tips.exists()


def test_threads_beyond_the_cores_are_lowered_with_a_warning(tmp_path, inputs, monkeypatch):
    import scopepilot.vision as vision
    from scopepilot.cli.track import available_cores

    asked = []
    real = vision.load_detector

    def spy(*args, **kwargs):
        asked.append(kwargs["threads"])
        return real(*args, **kwargs)

    monkeypatch.setattr(vision, "load_detector", spy)
    res = runner.invoke(app, ["track", str(inputs["video"]), "--model", SYN, "--csv", str(tmp_path / "t.csv"),
                              "--threads", "10000", "--max-frames", "1"])
    assert res.exit_code == 0, res.output
    cores = available_cores()
    assert asked == [cores]  # ONNX Runtime never gets 10 000 threads
    assert f"warning: --threads 10000 is more than the {cores} CPU core(s) available; using {cores}" in res.stderr


@pytest.mark.parametrize("args, option", [
    (["--r", "-1"], "--r"),
    (["--R", "0"], "--R"),
    (["--vmax", "5"], "--vmax"),
    (["--vmax", "nan"], "--vmax"),
    (["--r", "300", "--R", "100"], "--r/--R"),
])
def test_speed_profile_options_are_named_without_pydantic_dumps(tmp_path, inputs, args, option):
    res = runner.invoke(app, ["track", str(inputs["video"]), "--model", SYN, "--csv", str(tmp_path / "t.csv"), *args])
    line = _one_error_line(res, option + ":")
    assert "validation error" not in line and "input_value" not in line


@pytest.mark.parametrize("content, words", [
    (b"perception: [a\n", "not valid YAML at line 2"),
    ("perception:\n  algorithm_b: {k_size: 5}\n".encode("utf-16"), "not a text file (binary or UTF-16)"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe\x00", "not a text file"),
    (b"\x00\x01\x02", "not a text file"),
    (b"tracks: {hold_s: 1, hold_s: 2}\n", "the key 'hold_s' is given twice"),
    (b"caf\xe9: 1\n", "not UTF-8 text"),
    (b"- 1\n- 2\n", "must be a YAML mapping"),
    (b"percepton: {}\n", "unknown section(s) percepton"),
    (b"perception: 3\n", "perception:"),
    (b"space_vector:\n  profile: {r_px: -4}\n", "space_vector.profile.r_px:"),
])
def test_a_malformed_config_is_one_line_naming_the_file(tmp_path, inputs, content, words):
    cfg = tmp_path / "bad config.yaml"
    cfg.write_bytes(content)
    res = runner.invoke(app, ["track", str(inputs["video"]), "--model", SYN, "--csv", str(tmp_path / "t.csv"),
                              "--config", str(cfg)])
    line = _one_error_line(res, f"--config {cfg}:")
    assert words in line and "validation error" not in line


def test_an_empty_config_file_means_the_defaults(tmp_path, inputs):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("# nothing set\nperception:\n")
    tables = []
    for extra in ([], ["--config", str(cfg)]):
        tips = tmp_path / f"t{len(tables)}.csv"
        res = runner.invoke(app, ["track", str(inputs["video"]), "--model", SYN, "--csv", str(tips), *extra])
        assert res.exit_code == 0, res.output
        tables.append(tips.read_text())
    assert tables[0] == tables[1] and len(tables[0].splitlines()) > 3


@pytest.mark.parametrize("where", ["input", "config", "model"])
def test_bracketed_names_are_printed_whole(tmp_path, inputs, where):
    odd = str(tmp_path / "[nope].mp4") if where == "input" else str(tmp_path / "[nope].yaml")
    args = {"input": [odd, "--model", SYN],
            "config": [str(inputs["video"]), "--model", SYN, "--config", odd],
            "model": [str(inputs["video"]), "--model", odd]}[where]
    res = runner.invoke(app, ["track", *args, "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 2 and "[nope]" in res.stderr, res.stderr


def test_sigterm_mid_run_leaves_a_playable_video_and_the_rows(tmp_path, frames):
    video = _write_video(tmp_path / "long.mp4", [frames[i % len(frames)].image for i in range(600)])
    out, tips = tmp_path / "a.mp4", tmp_path / "t.csv"
    cmd = [sys.executable, "-c", "from scopepilot.cli import main; main()", "track", str(video), "--model", SYN,
           "--out", str(out), "--csv", str(tips), "--threads", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if tips.exists() and len(tips.read_text().splitlines()) > 8:  # header + a few frames
                break
            time.sleep(0.1)
        assert proc.poll() is None, "track finished before it could be killed: " + proc.communicate()[1]
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err  # the Ctrl-C path, not death by the signal
    assert "interrupted" in err
    rows = _csv_frames(tips)
    n_video = _video_frames(out)
    assert 0 < len(rows) < 600 and rows == set(range(len(rows)))
    assert n_video > 0 and abs(n_video - len(rows)) <= 1


def test_run_track_refuses_a_degenerate_field_of_view(tmp_path, inputs):
    from scopepilot.control.space_vector import SpaceVectorParams
    from scopepilot.vision import TipPipeline, load_detector
    from scopepilot.vision.sources import open_source
    from scopepilot.vision.tracker import run_track

    for hfov in (0.0, math.pi, float("nan")):
        with pytest.raises(ValueError, match="hfov_rad"):
            run_track(open_source(str(inputs["video"])), TipPipeline(load_detector(SYNTHETIC_MODEL)),
                      tmp_path / "t.csv", None, SpaceVectorParams(), hfov)
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("fps", [float("nan"), float("inf"), 0.0])
def test_open_source_refuses_a_frame_rate_that_gives_no_finite_times(inputs, fps):
    from scopepilot.vision.sources import open_source

    with pytest.raises(ValueError, match="fps"):
        open_source(str(inputs["folder"]), fps=fps)


def test_input_files_are_the_frames_read(inputs):
    from scopepilot.vision.sources import input_files

    assert input_files(str(inputs["video"])) == [inputs["video"]]
    assert input_files(str(inputs["folder"])) == sorted(inputs["folder"].glob("*.png"))
    assert input_files("0") == []


def test_help_texts_keep_their_bracketed_words():
    # Rich reads "[tr_min, tr_max]" in a help text as markup and prints nothing of it
    res = CliRunner().invoke(app, ["track", "--help"], env={"COLUMNS": "300"})
    assert res.exit_code == 0
    assert "instead of the fixed band tr_min..tr_max" in res.output
