"""`scopepilot stats`: bad --out, unreadable input and bad options are one-line errors (exit 2)."""

from __future__ import annotations

import errno
import json
import os

import pytest
from typer.testing import CliRunner

from clinical_blobs import BlobDetectorFactory
from clinical_cli import assert_one_line_error
from clinical_labels import write_endovis
from scopepilot.cli import app
from scopepilot.clinical.engine import EngineConfig
from scopepilot.clinical.pipeline import run_stats

runner = CliRunner()
FRAMES = [[("tool1", 400.0, 300.0)], [("tool1", 300.0, 200.0), ("tool2", 500.0, 250.0)]]


def _stats(*args):
    return runner.invoke(app, ["stats", *map(str, args)])


def test_out_inside_source_is_refused_before_any_work(tmp_path):
    src = tmp_path / "labels"
    src.mkdir()
    write_endovis(src / "seq.json", FRAMES)
    assert_one_line_error(_stats(src, "--out", src / "out"), "--out", "lies inside the input",
                          "Choose an output folder outside it")
    assert not (src / "out").exists()
    assert_one_line_error(_stats(src, "--out", src), "is the input")
    # the source is untouched, so a run into a proper folder still counts exactly its frames
    res = _stats(src, "--out", tmp_path / "run", "--workers", "1", "--no-figures")
    assert res.exit_code == 0 and "1 video(s) (0 from cache), 2 frames, 3 tips" in res.stdout


def test_binary_json_is_a_one_line_error_naming_the_file(tmp_path):
    bad = tmp_path / "[scan].json"  # brackets: Rich markup must not swallow them
    bad.write_bytes(bytes(range(256)) * 4)
    assert_one_line_error(_stats(bad, "--out", tmp_path / "run"), "[scan].json", "not a text file",
                          "pass the label file itself")


def test_missing_bracketed_source_keeps_its_name(tmp_path):
    assert_one_line_error(_stats(tmp_path / "[nope].json", "--out", tmp_path / "run"),
                          "[nope].json: no such file")


def test_read_only_out_is_a_one_line_error(tmp_path, monkeypatch):
    src = write_endovis(tmp_path / "seq.json", FRAMES)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.geteuid() == 0:  # root writes anywhere: deny what the permission bits deny for a user
        real = os.access
        monkeypatch.setattr("scopepilot.outputs.os.access",
                            lambda p, mode: False if (mode & os.W_OK and str(p) == str(ro)) else real(p, mode))
    try:
        assert_one_line_error(_stats(src, "--out", ro), f"--out: cannot write into {ro}",
                              "choose a writable folder")
    finally:
        ro.chmod(0o755)


def test_out_under_a_file_is_a_one_line_error(tmp_path):
    src = write_endovis(tmp_path / "seq.json", FRAMES)
    (tmp_path / "notes.txt").write_text("")
    assert_one_line_error(_stats(src, "--out", tmp_path / "notes.txt" / "run"), "which is a file")


def test_a_write_failure_midway_is_a_one_line_error(tmp_path, monkeypatch):
    src = write_endovis(tmp_path / "seq.json", FRAMES)
    out = tmp_path / "run"

    def disk_full(path, text):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr("scopepilot.clinical.pipeline.atomic_write_text", disk_full)
    assert_one_line_error(_stats(src, "--out", out, "--workers", "1", "--no-figures"),
                          f"--out: cannot write {out}", "No space left on device", "free space")


@pytest.mark.parametrize("args, needles", [
    (["--workers", "nan"], ["--workers: must be a whole number of workers", "'nan'"]),
    (["--workers", "0"], ["--workers: must be from 1 to"]),
    (["--width", "inf", "--height", "576"], ["--width: must be a whole number of pixels", "'inf'"]),
    (["--width", "1e300", "--height", "576"], ["--width", "'1e300'"]),
    (["--width", "720", "--height", "99999999"], ["--height: must be from 1 to 65535 pixels"]),
    (["--width", "720"], ["--width/--height: give both or neither"]),
    (["--kind", "[labels]"], ["--kind: must be one of auto, endovis", "'[labels]'"]),
    (["--engine", "spark"], ["--engine: must be one of local, ray"]),
    (["--ratio-50", "median"], ["--ratio-50: must be one of percentile, mean"]),
    (["--address", "auto"], ["--address is only for --engine ray"]),
    (["--model", "[m].onnx"], ["--model: [m].onnx is not a file"]),
])
def test_bad_options_are_one_line_errors(tmp_path, args, needles):
    src = write_endovis(tmp_path / "seq.json", FRAMES)
    assert_one_line_error(_stats(src, "--out", tmp_path / "run", *args), *needles)
    assert not (tmp_path / "run").exists()


def test_a_failed_rerun_leaves_no_earlier_table_behind(blob_videos, tmp_path):
    root, _ = blob_videos
    out = tmp_path / "run"
    report, _ = run_stats(root, out, detector_factory=BlobDetectorFactory(), config=EngineConfig(workers=1))
    assert (out / "table.csv").is_file() and (out / "positions_cumulative.png").is_file()
    marker = tmp_path / "crash"
    marker.write_text("")
    report, table = run_stats(root, out, detector_factory=BlobDetectorFactory(str(marker), fail_at=35),
                              config=EngineConfig(workers=1), use_cache=False)
    assert table is None and report.status == "failed"
    # the old table described other data; next to this report it would pass for this run's result
    assert not (out / "table.csv").exists() and not (out / "positions_cumulative.png").exists()
    assert json.loads((out / "report.json").read_text())["status"] == "failed"


def test_a_second_run_into_the_same_folder_is_refused(tmp_path):
    from scopepilot.outputs import OutputLock

    src = write_endovis(tmp_path / "seq.json", FRAMES)
    out = tmp_path / "run"
    with OutputLock(out):  # another run holds the folder
        assert_one_line_error(_stats(src, "--out", out, "--workers", "1"), "is in use by a running scopepilot",
                              f"(pid {os.getpid()})")
    assert not (out / "report.json").exists()
