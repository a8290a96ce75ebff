"""What `simulate`, `compare` and `demo` leave in --out: interrupted runs, refused outputs, whole files,
one-line errors."""

from __future__ import annotations

import csv
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from scenario_helpers import scenario_dict
from scopepilot.cli import app
from scopepilot.outputs import OutputLock
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.sim.output import FIGURES, VIDEOS
from scopepilot.sim.timeseries import read_csv

runner = CliRunner()
CLI = [sys.executable, "-c", "from scopepilot.cli import main; main()"]


def _runs(monkeypatch) -> list[str]:
    """Record every closed-loop run started in this process (to prove a refusal came before it)."""
    calls: list[str] = []
    real = ClosedLoopSimulator.run

    def run(self, *args, **kwargs):
        calls.append(self.scenario.name)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ClosedLoopSimulator, "run", run)
    return calls


def _one_line_error(result, *needles: str) -> str:
    """The single stderr line of a refused command, checked for each needle and for no pydantic dump."""
    err = result.stderr.strip()
    assert result.exit_code == 2, result.output
    assert err.count("\n") == 0 and err.startswith("error: "), err
    assert "https://" not in err and "Traceback" not in result.output
    for needle in needles:
        assert needle in err, err
    return err


def _terminate_while_stepping(args: list[str], out: Path, stepping_s: float):
    """Start the CLI, wait for its lock on ``out`` (taken just before the first step), let it step, SIGTERM it."""
    proc = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while not (out / OutputLock.NAME).exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the run never started: {proc.communicate()}")
        time.sleep(0.05)
    time.sleep(stepping_s)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=180)
    return proc.returncode, stdout, stderr


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".part") or ".partial." in p.name)


# ---------------------------------------------------------------- 1. Ctrl-C / SIGTERM keeps what was computed

def test_sigterm_writes_the_steps_done_marked_interrupted_and_a_second_run_is_refused(tmp_path):
    out = tmp_path / "ivc"
    args = ["simulate", "--scenario", "IV-C", "--duration", "600", "--no-figures", "--out", str(out)]
    proc = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while not (out / OutputLock.NAME).exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        # 4. while it runs, a second run into the same folder is refused at once, naming --out
        second = runner.invoke(app, ["simulate", "--scenario", "IV-E", "--duration", "0.1", "--out", str(out)])
        _one_line_error(second, "--out", "in use", str(proc.pid))
        time.sleep(2.0)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and "interrupted" in m["error"]
    assert 0 < m["steps"] < 300_000 and m["scenario"] == "IV-C"  # the other run wrote nothing here
    assert len(read_csv(out / "timeseries.csv")["t_s"]) == m["steps"]
    assert m["duration_s"] == pytest.approx(m["steps"] * 0.002)
    assert "Run interrupted" in (out / "report.html").read_text()
    assert not (out / OutputLock.NAME).exists() and _leftovers(out) == []


def test_sigterm_during_compare_keeps_the_rows_so_far_marked(tmp_path):
    out = tmp_path / "cmp"
    rc, _, stderr = _terminate_while_stepping(
        ["compare", "--scenario", "IV-C,IV-E", "--controller", "space-vector", "--duration", "600",
         "--out", str(out)], out, stepping_s=2.0)
    assert rc == 130, stderr
    rows = list(csv.DictReader(open(out / "compare.csv")))
    assert [(r["scenario"], r["status"]) for r in rows] == [("IV-C", "interrupted")]
    assert 0 < int(rows[0]["steps"]) < 300_000
    assert "Interrupted" in (out / "compare.md").read_text() and (out / "compare.png").stat().st_size > 0


def test_sigterm_during_a_vision_run_writes_its_steps_and_a_finished_video(tmp_path):
    pytest.importorskip("mujoco")
    cv2 = pytest.importorskip("cv2")
    out = tmp_path / "vis"
    rc, _, stderr = _terminate_while_stepping(
        ["simulate", "--scenario", "IV-D", "--vision", "--perception", "mask", "--duration", "600",
         "--no-figures", "--out", str(out)], out, stepping_s=12.0)  # MuJoCo and the first frames take seconds
    assert rc == 130, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["steps"] > 0 and m["frames_rendered"] > 0
    assert len(read_csv(out / "timeseries.csv")["t_s"]) == m["steps"]
    # the video is closed and moved into place: one frame per rendered frame, no temporary left
    cap = cv2.VideoCapture(str(out / "endoscope.mp4"))
    frames = 0
    while cap.read()[0]:
        frames += 1
    # the signal may land between writing a frame and counting it: one frame either way
    assert abs(frames - m["frames_rendered"]) <= 1 and frames > 0
    assert (out / "endoscope.webm").stat().st_size > 0 and _leftovers(out) == []


# ---------------------------------------------------------------- 2. --out checked before the run

def _bad_outs(tmp_path: Path):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    return {"a file": (a_file, "is a file"), "under a file": (a_file / "sub", "which is a file")}


@pytest.mark.parametrize("case", ["a file", "under a file"])
@pytest.mark.parametrize("command", [["simulate", "--scenario", "IV-C", "--duration", "0.2"],
                                     ["simulate", "--scenario", "all", "--duration", "0.2"],
                                     ["compare", "--scenario", "IV-C", "--controller", "ibvs", "--duration", "0.2"],
                                     ["demo", "--duration", "0.2"]])
def test_an_unusable_out_is_refused_before_the_run(tmp_path, monkeypatch, command, case):
    calls = _runs(monkeypatch)
    out, why = _bad_outs(tmp_path)[case]
    _one_line_error(runner.invoke(app, [*command, "--out", str(out)]), "--out", why)
    assert calls == []


def test_a_scenario_folder_of_all_that_is_a_file_is_refused_before_any_run(tmp_path, monkeypatch):
    calls = _runs(monkeypatch)
    (tmp_path / "IV-C").write_text("mine")
    _one_line_error(runner.invoke(app, ["simulate", "--scenario", "all", "--duration", "0.2",
                                        "--out", str(tmp_path)]), "--out", "IV-C")
    assert calls == [] and (tmp_path / "IV-C").read_text() == "mine"


def test_a_read_only_out_is_refused_before_the_run(tmp_path, monkeypatch):
    if os.geteuid() == 0:  # root may write into a read-only folder: nothing to refuse (a path under a file is above)
        pytest.skip("root writes into read-only folders")
    calls = _runs(monkeypatch)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        _one_line_error(runner.invoke(app, ["simulate", "--duration", "0.2", "--out", str(ro)]),
                        "--out", "permission denied")
    finally:
        ro.chmod(0o700)
    assert calls == []


# ---------------------------------------------------------------- 3. whole files, metrics.json last

def test_a_write_failing_half_way_through_the_csv_leaves_no_half_file_and_says_failed(tmp_path, monkeypatch):
    def disk_full_half_way(fh, data, **kwargs):
        fh.write("0.1,0.2,")  # half a row reaches the disk, then the disk is full
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savetxt", disk_full_half_way)
    out = tmp_path / "run"
    result = runner.invoke(app, ["simulate", "--scenario", "IV-C", "--duration", "0.2", "--no-figures",
                                 "--out", str(out)])
    assert result.exit_code == 1, result.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed"
    assert "timeseries.csv" in m["error"] and "No space left" in m["error"]
    assert not (out / "timeseries.csv").exists() and _leftovers(out) == []
    assert 'href="timeseries.csv"' not in (out / "report.html").read_text()


# ---------------------------------------------------------------- 4. one run per folder

def test_compare_into_a_folder_in_use_is_refused_up_front(tmp_path, monkeypatch):
    calls = _runs(monkeypatch)
    with OutputLock(tmp_path):
        result = runner.invoke(app, ["compare", "--scenario", "IV-C", "--controller", "ibvs", "--duration", "0.2",
                                     "--out", str(tmp_path)])
    _one_line_error(result, "--out", "in use")
    assert calls == [] and not (tmp_path / "compare.csv").exists()


# ---------------------------------------------------------------- 5. a reused --out holds this run's files only

def test_a_reused_out_holds_only_this_runs_files_and_keeps_the_users(tmp_path):
    out = tmp_path / "run"
    first = runner.invoke(app, ["simulate", "--scenario", "IV-C", "--duration", "0.2", "--out", str(out)])
    assert first.exit_code == 0, first.output
    assert all((out / name).exists() for name in FIGURES)
    for name in VIDEOS:  # as a --vision run leaves them
        (out / name).write_bytes(b"an older run's video")
    (out / ".timeseries.csv.x1y2.part").write_text("a killed run's temporary")
    (out / "notes.txt").write_text("mine")
    second = runner.invoke(app, ["simulate", "--scenario", "IV-C", "--duration", "0.2", "--no-figures",
                                 "--out", str(out)])
    assert second.exit_code == 0, second.output
    assert [n for n in (*FIGURES, *VIDEOS) if (out / n).exists()] == []
    assert _leftovers(out) == [] and (out / "notes.txt").read_text() == "mine"
    assert "pixel_distance.png" not in (out / "report.html").read_text()


def test_one_scenario_after_all_and_all_after_one_leave_no_results_of_the_other(tmp_path):
    out = tmp_path / "mix"
    assert runner.invoke(app, ["simulate", "--scenario", "IV-C", "--duration", "0.1", "--out", str(out)]).exit_code == 0
    res = runner.invoke(app, ["simulate", "--scenario", "all", "--duration", "0.1", "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert not (out / "metrics.json").exists() and not (out / "pixel_distance.png").exists()  # the single run's
    assert (out / "IV-E" / "metrics.json").is_file()
    (out / "IV-A" / "notes.txt").write_text("mine")
    res = runner.invoke(app, ["simulate", "--scenario", "IV-C", "--duration", "0.1", "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "metrics.json").is_file() and not (out / "IV-E").exists()  # the `all` run's folders are gone
    assert sorted(p.name for p in (out / "IV-A").iterdir()) == ["notes.txt"]  # ...but never a user's file


def test_an_input_inside_out_under_a_name_the_run_writes_is_refused(tmp_path):
    out = tmp_path / "sd"
    assert runner.invoke(app, ["simulate", "--scenario", "IV-C", "--duration", "0.1", "--no-figures",
                               "--out", str(out)]).exit_code == 0
    kept = (out / "scenario.json").read_bytes()
    res = runner.invoke(app, ["simulate", "-f", str(out / "scenario.json"), "--duration", "0.05", "--out", str(out)])
    assert res.exit_code == 2 and "is an input, and the run writes scenario.json" in " ".join(res.output.split())
    assert (out / "scenario.json").read_bytes() == kept


# ---------------------------------------------------------------- 6. nothing to run is refused

def test_a_duration_shorter_than_one_step_is_refused(tmp_path, monkeypatch):
    calls = _runs(monkeypatch)
    _one_line_error(runner.invoke(app, ["simulate", "--duration", "0.0005", "--out", str(tmp_path / "o")]),
                    "--duration: ", "one control step")
    _one_line_error(runner.invoke(app, ["compare", "--duration", "0.0005", "--out", str(tmp_path / "c")]),
                    "--duration: ", "one control step")
    f = tmp_path / "short.yaml"
    f.write_text(yaml.safe_dump(scenario_dict(duration=0.0005)))
    result = runner.invoke(app, ["simulate", "--scenario-file", str(f), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and str(f) in result.stderr and "one control step" in result.stderr
    assert calls == [] and not (tmp_path / "o").exists() and not (tmp_path / "c").exists()


@pytest.mark.parametrize("option", ["--scenario", "--controller", "--robot"])
def test_compare_with_an_empty_list_is_refused(tmp_path, option):
    _one_line_error(runner.invoke(app, ["compare", option, ",", "--out", str(tmp_path / "c")]),
                    f"{option}: no {option[2:]} given")
    assert not (tmp_path / "c").exists()


# ---------------------------------------------------------------- 7. --dt / --duration in one line

@pytest.mark.parametrize("args, needle", [
    (["--dt", "-1"], "--dt: must be greater than 0"),
    (["--dt", "nan"], "--dt: must be a finite number"),
    (["--dt", "0.5"], "--dt: Input should be less than or equal to 0.1"),
    (["--duration", "1e9"], "--duration: Input should be less than or equal to 3600"),
    (["--duration", "inf"], "--duration: must be a finite number"),
    (["--duration", "3600", "--dt", "0.0001"], "--duration/--dt: "),
])
def test_bad_timing_options_are_one_line_naming_the_option(tmp_path, monkeypatch, args, needle):
    calls = _runs(monkeypatch)
    _one_line_error(runner.invoke(app, ["simulate", *args, "--out", str(tmp_path / "o")]), needle)
    assert calls == []


@pytest.mark.parametrize("command", [["compare"], ["demo"]])
def test_compare_and_demo_name_a_bad_duration_in_one_line(tmp_path, command):
    _one_line_error(runner.invoke(app, [*command, "--duration", "1e9", "--out", str(tmp_path / "o")]),
                    "--duration: Input should be less than or equal to 3600")


# ---------------------------------------------------------------- 8. bracketed user text is shown, not eaten

def test_bracketed_file_and_scenario_names_are_printed_as_typed(tmp_path):
    missing = tmp_path / "[nope].yaml"
    _one_line_error(runner.invoke(app, ["simulate", "--scenario-file", str(missing), "--out", str(tmp_path / "o")]),
                    "[nope].yaml: no such scenario file")
    f = tmp_path / "[odd].yaml"
    f.write_text(yaml.safe_dump(scenario_dict(name="[bold]odd[/bold]", duration=0.1)))
    result = runner.invoke(app, ["simulate", "--scenario-file", str(f), "--no-figures", "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    assert "[bold]odd[/bold]" in result.stdout  # the summary table shows the scenario's name as written


# ---------------------------------------------------------------- siblings: vision options, demo, compare failures

def _arm_stops_after(monkeypatch, calls: int, exc: BaseException) -> None:
    """Make the safety layer raise ``exc`` from its ``calls``-th plan on (an interrupt or a crash mid-run)."""
    from scopepilot.robot.safe_arm import SafeArm

    real, count = SafeArm.execute, {"n": 0}

    def execute(self, *args, **kwargs):
        count["n"] += 1
        if count["n"] >= calls:
            raise exc
        return real(self, *args, **kwargs)

    monkeypatch.setattr(SafeArm, "execute", execute)


@pytest.mark.parametrize("args, needle", [
    (["--camera-rate", "0"], "--camera-rate: must be in"),
    (["--latency", "nan"], "--latency: must be in"),
    (["--hold", "-1"], "--hold: must be in"),
])
def test_bad_vision_options_are_one_line_naming_the_option(tmp_path, monkeypatch, args, needle):
    pytest.importorskip("mujoco")
    calls = _runs(monkeypatch)
    _one_line_error(runner.invoke(app, ["simulate", "--vision", *args, "--out", str(tmp_path / "o")]), needle)
    assert calls == []


def test_a_demo_interrupted_in_its_geometric_run_writes_it_skips_vision_and_clears_the_old_page(tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    out = tmp_path / "demo"
    (out / "vision").mkdir(parents=True)
    (out / "report.html").write_text("an older demo's page")
    (out / "vision" / "endoscope.mp4").write_bytes(b"an older demo's video")
    (out / "vision" / "notes.txt").write_text("mine")
    _arm_stops_after(monkeypatch, 100, KeyboardInterrupt())
    result = runner.invoke(app, ["demo", "--duration", "5", "--out", str(out)])
    assert result.exit_code == 130, result.output
    m = json.loads((out / "geometric" / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["steps"] > 0
    assert len(read_csv(out / "geometric" / "timeseries.csv")["t_s"]) == m["steps"]
    assert not (out / "report.html").exists() and not (out / "vision" / "endoscope.mp4").exists()
    assert not (out / "vision" / "metrics.json").exists() and (out / "vision" / "notes.txt").read_text() == "mine"


def test_compare_marks_a_failed_run_and_exits_1(tmp_path, monkeypatch):
    _arm_stops_after(monkeypatch, 30, RuntimeError("arm fault"))
    out = tmp_path / "cmp"
    result = runner.invoke(app, ["compare", "--scenario", "IV-C", "--controller", "ibvs", "--duration", "0.2",
                                 "--out", str(out)])
    assert result.exit_code == 1, result.output
    [row] = list(csv.DictReader(open(out / "compare.csv")))
    assert row["status"] == "failed" and "arm fault" in row["error"]
