"""Impossible tip positions: outside the image → frame left out and counted; NaN → one-line error.

Whatever the labels, Appendix G's advice stays inside the image (R never beyond the half diagonal).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from clinical_cli import assert_one_line_error
from clinical_labels import write_endovis, write_yolo
from scopepilot.cli import app
from scopepilot.clinical.engine import EngineConfig
from scopepilot.clinical.pipeline import run_stats

runner = CliRunner()
D_720x576 = math.hypot(360, 288)
GOOD = [[("tool1", 360.0 + 10 * k, 288.0)] for k in range(1, 9)]  # 10 .. 80 px from the centre


def test_tips_outside_the_image_leave_their_frame_out_and_bound_the_advice(tmp_path):
    frames = GOOD + [[("tool1", 1e300, 3.0), ("tool2", 400.0, 288.0)],  # absurd: the whole frame goes
                     [("tool2", -5.0, 100.0)]]
    labels = write_endovis(tmp_path / "seq.json", frames)
    report, table = run_stats(labels, tmp_path / "run", config=EngineConfig(workers=1), figures=False)
    assert (report.notes["tips_outside_image"], report.notes["frames_excluded_for_invalid_tip"]) == (2, 2)
    assert report.frames == 8 and report.tips == 8  # the valid tip beside the absurd one is not counted
    assert "2 frame(s) left out: 2 tip(s) outside the 720x576 image" in report.excluded["seq.json"]
    total = table.row("Cumulative case", "Total", "ratio")
    assert total.p98 == pytest.approx(np.percentile(np.arange(10, 90, 10), 98) / D_720x576)
    a = report.advice
    assert a.R_max_px == pytest.approx(total.p98 * D_720x576) and a.R_max_px <= a.half_diagonal_px


def test_stats_cli_warns_about_left_out_frames_and_prints_bounded_r(tmp_path):
    labels = write_endovis(tmp_path / "seq.json", GOOD + [[("tool1", 1e300, 3.0)]])
    res = runner.invoke(app, ["stats", str(labels), "--out", str(tmp_path / "run"), "--workers", "1",
                              "--no-figures"])
    assert res.exit_code == 0, res.output
    assert "warning: seq.json: 1 frame(s) left out: 1 tip(s) outside the 720x576 image" in res.stdout
    r_max = float(res.stdout.split("r < R <= ")[1].split(" px")[0])
    assert r_max <= D_720x576 and r_max == pytest.approx(np.percentile(np.arange(10, 90, 10), 98), abs=0.05)


def test_every_tip_outside_the_image_is_an_input_error(tmp_path):
    csv = tmp_path / "run.csv"
    csv.write_text("frame,u_px,v_px,class_name\n0,1500,900,grasper\n1,1600,1000,grasper\n")
    res = runner.invoke(app, ["stats", str(csv), "--out", str(tmp_path / "o"), "--width", "640",
                              "--height", "480", "--no-figures"])
    assert_one_line_error(res, "no tips found", "2 tips were left out", "--width/--height")


def test_nan_in_endovis_labels_is_a_one_line_error_naming_file_frame_and_field(tmp_path):
    labels = write_endovis(tmp_path / "seq.json", GOOD + [[("tool2", float("nan"), 3.0)]])
    res = runner.invoke(app, ["stats", str(labels), "--out", str(tmp_path / "run")])
    assert_one_line_error(res, "seq.json, frame 8", "HeadPoint tool2 has x=nan", "fix or delete")
    assert not (tmp_path / "run").exists()  # refused before any work


def test_nan_in_a_track_csv_is_a_one_line_error(tmp_path):
    csv = tmp_path / "run.csv"
    csv.write_text("frame,u_px,v_px,class_name\n0,320,240,grasper\n1,nan,240,grasper\n")
    res = runner.invoke(app, ["stats", str(csv), "--out", str(tmp_path / "o"), "--width", "640",
                              "--height", "480"])
    assert_one_line_error(res, "run.csv, line 3", "u_px, v_px must be finite", "'nan'")


def test_nan_in_a_yolo_label_is_a_one_line_error(tmp_path):
    labels = write_yolo(tmp_path / "data", ["grasper", "hook"])
    (labels / "seq1" / "f_0003.txt").write_text("0 nan 0.5 0.1 0.1\n")
    res = runner.invoke(app, ["stats", str(labels), "--out", str(tmp_path / "o"), "--workers", "1"])
    assert_one_line_error(res, "f_0003.txt, line 1", "cx, cy must be finite")


def test_params_refuses_a_table_whose_ratios_leave_the_image(tmp_path):
    table = tmp_path / "table.csv"
    table.write_text("case,instrument,statistic,p2,p25,p50,p75,p98,mean\n"
                     "Cumulative case,Total,ratio,0.1,0.3,0.5,0.9,3.0e297,1e297\n")
    res = runner.invoke(app, ["params", "--width", "720", "--height", "576", "--table", str(table)])
    assert_one_line_error(res, "'Cumulative case'/'Total'", "beyond 1", "outside the image")


def test_report_json_counts_the_left_out_tips(tmp_path):
    labels = write_endovis(tmp_path / "seq.json", GOOD + [[("tool1", 2000.0, 3.0)]])
    run_stats(labels, tmp_path / "run", config=EngineConfig(workers=1), figures=False)
    saved = json.loads((tmp_path / "run" / "report.json").read_text())
    assert saved["notes"]["tips_outside_image"] == 1 and "seq.json" in saved["excluded"]


@pytest.mark.parametrize("where", [(360.0, 288.0), (0.0, 0.0)])
def test_tips_all_at_one_distance_give_a_table_and_no_advice(tmp_path, where):
    # all at the centre gave "0.0 <= r <= 0.0 px"; all in a corner "461 <= r <= 461, r < R <= 461"
    labels = write_endovis(tmp_path / "seq.json", [[("tool1", *where)]] * 6)
    out = tmp_path / "run"
    res = runner.invoke(app, ["stats", str(labels), "--out", str(out), "--workers", "1", "--no-figures"])
    assert res.exit_code == 0, res.output
    assert "Appendix G for" not in res.stdout and "no Appendix G advice" in res.output and "no spread" in res.output
    assert (out / "table.csv").is_file() and not (out / "params.txt").exists()
    assert "no spread" in json.loads((out / "report.json").read_text())["no_advice"]
