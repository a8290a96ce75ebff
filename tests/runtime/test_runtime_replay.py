"""Replay: the logged controller, re-run on the logged inputs, reproduces the logged commands bit for bit;
a changed command is found to the last bit; ``scopepilot replay`` reports it, and fails in one line on a bad file."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("mcap")
pytest.importorskip("foxglove")

from typer.testing import CliRunner  # noqa: E402

from scopepilot.cli import replay as _replay_command  # noqa: E402,F401  (registers `replay` on the app)
from scopepilot.cli.app import app  # noqa: E402
from scopepilot.control.state import ControllerMemory  # noqa: E402
from scopepilot.runtime.log import RunLog  # noqa: E402
from scopepilot.runtime.replay import abs_difference, compare_commands, replay_log, same_bits  # noqa: E402
from test_runtime_log import T0, closed_loop, log_step, write_closed_loop  # noqa: E402

runner = CliRunner()


@pytest.mark.parametrize("kind", ["space-vector", "aehr", "ibvs"])
def test_replay_reproduces_every_logged_command_bit_for_bit(tmp_path, kind):
    path = tmp_path / "run.mcap"
    logged, _ = write_closed_loop(path, n=300, kind=kind)
    report = replay_log(path)
    assert report.exact and report.mismatches == 0 and report.max_abs_difference == 0.0
    assert (report.periods, report.replayed, report.skipped, report.memory_resets) == (300, 300, 0, 0)
    assert report.controllers == (kind,) and not report.cut
    assert report.first_t_s == logged[0][0] and report.last_t_s == logged[-1][0]


def test_a_one_ulp_change_in_a_logged_command_is_found(tmp_path):
    path = tmp_path / "run.mcap"
    with RunLog(path) as log:
        for k, (t, memory_in, step, pilot) in enumerate(closed_loop(120)):
            if k == 100:  # what a controller that drifted by one bit would have logged
                v = step.command.p_cam_dot.copy()
                v[0] = np.nextafter(v[0], np.inf)
                step = replace(step, command=replace(step.command, p_cam_dot=v))
                ulp, t_changed = abs(v[0] - np.nextafter(v[0], -np.inf)), t
            log_step(log, t, memory_in, step, pilot)
    report = replay_log(path)
    assert report.mismatches == 1 and not report.exact
    assert report.listed[0].t_s == t_changed and report.listed[0].fields == ("p_cam_dot",)
    assert 0 < report.max_abs_difference <= ulp


def test_a_memory_the_loop_reset_is_followed_and_counted(tmp_path):
    path = tmp_path / "run.mcap"
    forced = {150: ControllerMemory(zoom="out")}
    with RunLog(path) as log:
        for t, memory_in, step, pilot in closed_loop(300, memory_at=forced):
            log_step(log, t, memory_in, step, pilot)
    report = replay_log(path)
    assert report.exact and report.memory_resets == 1


def test_periods_without_a_command_are_skipped_and_keep_the_memory(tmp_path):
    path = tmp_path / "run.mcap"
    with RunLog(path) as log:
        for k, (t, memory_in, step, pilot) in enumerate(closed_loop(200)):
            log_step(log, t, memory_in, step, pilot)
            if k % 10 == 0:  # a period where the supervisor let nothing run (mode none)
                log.period(t + 0.001, measured=step.measured, mode="none")
    report = replay_log(path)
    assert report.exact and (report.replayed, report.skipped, report.periods) == (200, 20, 220)


def test_bitwise_comparison():
    assert same_bits(np.array([0.0, np.nan]), np.array([0.0, -np.nan]))  # NaNs are equal whatever their payload
    assert not same_bits(0.0, -0.0) and abs_difference(0.0, -0.0) == 0.0
    assert not same_bits(None, 0.0) and abs_difference(None, 0.0) == np.inf
    assert abs_difference(np.array([1.0, np.inf]), np.array([1.5, np.inf])) == 0.5
    step = next(closed_loop(1))[2]
    assert compare_commands(step.command, step.command) == ((), 0.0)
    other = replace(step.command, psi_target=None if step.command.psi_target is not None else 0.0)
    assert compare_commands(step.command, other)[0] == ("psi_target",)


# ---------------------------------------------------------------- the command line
def test_scopepilot_replay_prints_and_writes_the_report(tmp_path):
    path = tmp_path / "run.mcap"
    with RunLog(path) as log:
        for t, memory_in, step, pilot in closed_loop(100):
            log_step(log, t, memory_in, step, pilot)
        log.event(T0 + 0.05, "TRACKING", "HOLDING", "tips_lost")
    out = tmp_path / "report.json"
    res = runner.invoke(app, ["replay", str(path), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "100 periods" in res.output and "reproduced exactly" in res.output and "tips_lost" in res.output
    report = json.loads(out.read_text())
    assert report["exact"] and report["periods"] == 100 and report["max_abs_difference"] == 0.0
    assert report["events"] == [{"t": T0 + 0.05, "from": "TRACKING", "to": "HOLDING", "cause": "tips_lost",
                                 "also": []}]
    assert report["cut"] is False


def test_scopepilot_replay_exits_1_when_a_command_differs(tmp_path):
    path = tmp_path / "run.mcap"
    with RunLog(path) as log:
        for k, (t, memory_in, step, pilot) in enumerate(closed_loop(50)):
            if k == 10:
                step = replace(step, command=replace(step.command, axial_speed=step.command.axial_speed + 1e-3))
            log_step(log, t, memory_in, step, pilot)
    res = runner.invoke(app, ["replay", str(path)])
    assert res.exit_code == 1 and "1 period(s) differ" in res.output and "axial_speed" in res.output


def _bad_file(folder, what: str):
    """A path that is no run log: missing, a folder, a text file, an empty file."""
    if what == "folder":
        return folder
    path = folder / f"{what}.mcap"
    if what == "text":
        path.write_text("not a log\n")
    elif what == "empty":
        path.write_bytes(b"")
    return path


@pytest.mark.parametrize("what, message", [("missing", "no such file"), ("folder", "is a folder"),
                                           ("text", "not an MCAP file"), ("empty", "not an MCAP file")])
def test_scopepilot_replay_refuses_a_bad_file_in_one_line(tmp_path, what, message):
    res = runner.invoke(app, ["replay", str(_bad_file(tmp_path, what))])
    assert res.exit_code == 2 and message in res.output
    assert len(res.output.strip().splitlines()) == 1 and "Traceback" not in res.output


def test_scopepilot_replay_refuses_to_write_the_report_over_the_log(tmp_path):
    path = tmp_path / "run.mcap"
    write_closed_loop(path, n=5)
    res = runner.invoke(app, ["replay", str(path), "--out", str(path)])
    assert res.exit_code == 2 and "destroy the input" in res.output
    assert replay_log(path).exact
