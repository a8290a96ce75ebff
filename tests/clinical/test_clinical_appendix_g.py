"""Appendix G on Table I reproduces the seed's rule; `scopepilot params`."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.clinical.appendix_g import half_diagonal, recommend_parameters
from scopepilot.clinical.table1 import TableError, seed_table

runner = CliRunner()


def test_seed_rule_for_1920x1080_total_row():
    a = recommend_parameters(seed_table(), 1920, 1080)
    d = math.hypot(960, 540)
    assert a.half_diagonal_px == pytest.approx(1101.45, abs=0.005)
    assert (a.case, a.instrument) == ("Cumulative case", "Total")
    assert (a.ratio_02, a.ratio_50, a.ratio_98) == (0.06, 0.38, 0.74)
    # printed ratio rows, not the px row (69.21 px) rescaled
    assert a.r_min_px == pytest.approx(0.06 * d) and a.r_min_px == pytest.approx(66.087, abs=1e-3)
    assert a.r_max_px == pytest.approx(0.38 * d)
    assert a.R_max_px == pytest.approx(0.74 * d) and a.R_max_px == pytest.approx(815.08, abs=0.01)
    assert a.R_min_px_exclusive == pytest.approx(a.r_min_px)


def test_mean_and_percentile_differ_where_the_table_does():
    t = seed_table()
    p = recommend_parameters(t, 1920, 1080, case="3", instrument="suction tube")
    m = recommend_parameters(t, 1920, 1080, case="3", instrument="Suction tube", ratio_50="mean")
    d = half_diagonal(1920, 1080)
    assert p.r_max_px == pytest.approx(0.49 * d) and m.r_max_px == pytest.approx(0.48 * d)
    assert p.r_min_px == m.r_min_px == pytest.approx(0.12 * d)
    assert p.R_max_px == pytest.approx(0.8 * d)
    sub = recommend_parameters(t, 1920, 1080, case="One-instrument case")
    assert sub.instrument == "Sub-total" and sub.ratio_98 == 0.68


def test_bad_input_names_field_and_choices():
    t = seed_table()
    with pytest.raises(TableError, match=r"--case: unknown case 'five'.*'Four-instruments case'"):
        recommend_parameters(t, 1920, 1080, case="five")
    with pytest.raises(TableError, match=r"--instrument: unknown instrument 'scalpel'.*'Bipolar forceps'"):
        recommend_parameters(t, 1920, 1080, instrument="scalpel")
    with pytest.raises(TableError, match="--height: image height must be a positive integer"):
        recommend_parameters(t, 1920, -2)
    with pytest.raises(TableError, match="--ratio-50"):
        recommend_parameters(t, 1920, 1080, ratio_50="median")


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 8000), st.integers(1, 8000),
       st.sampled_from(["cumulative", "1", "2", "3", "4"]),
       st.sampled_from(["Dissecting-knot forceps(curved)", "Bipolar forceps", "Duck-jaw forceps",
                        "Suction tube", None]), st.sampled_from(["percentile", "mean"]))
def test_ranges_scale_with_half_diagonal_and_are_ordered(w, h, case, inst, r50):
    a = recommend_parameters(seed_table(), w, h, case=case, instrument=inst, ratio_50=r50)
    d = math.hypot(w / 2, h / 2)
    assert a.r_min_px == pytest.approx(a.ratio_02 * d)
    assert a.r_max_px == pytest.approx(a.ratio_50 * d)
    assert a.R_max_px == pytest.approx(a.ratio_98 * d)
    assert 0 < a.r_min_px <= a.r_max_px < a.R_max_px <= d


def test_params_cli_prints_ranges_k_and_vmax():
    res = runner.invoke(app, ["params", "--width", "1920", "--height", "1080"])
    assert res.exit_code == 0, res.output
    out = res.output
    assert "D = 1101.45 px" in out
    assert "66.09 px <= r <= 418.55 px" in out
    assert "r < R <= 815.08 px" in out
    assert "0 < K < 10" in out and "300 mm/s" in out
    assert "printed ratio rows" in out


def test_params_cli_json_and_errors(tmp_path):
    res = runner.invoke(app, ["params", "--width", "720", "--height", "576", "--case", "2",
                              "--instrument", "Bipolar forceps", "--json"])
    assert res.exit_code == 0
    data = json.loads(res.output)
    assert data["ratio_02"] == 0.05 and data["R_max_px"] == pytest.approx(0.6 * math.hypot(360, 288))
    bad = runner.invoke(app, ["params", "--width", "720", "--height", "576", "--case", "9"])
    assert bad.exit_code == 2 and "valid choices" in bad.output
    broken = tmp_path / "t.csv"
    broken.write_text("case,instrument\nx,y\n")
    res = runner.invoke(app, ["params", "--width", "720", "--height", "576", "--table", str(broken)])
    assert res.exit_code == 2 and "missing column(s) statistic" in res.output


@pytest.mark.parametrize("args, needles", [
    (["--width", "nan", "--height", "576"], ["--width: must be a whole number of pixels", "'nan'"]),
    (["--width", "inf", "--height", "576"], ["--width", "'inf'"]),
    (["--width", "720", "--height", "-inf"], ["--height", "'-inf'"]),
    (["--width", "1e300", "--height", "576"], ["--width", "'1e300'"]),
    (["--width", "720.5", "--height", "576"], ["--width", "'720.5'"]),
    (["--width", "99999999999999999999", "--height", "576"], ["--width: must be from 1 to 65535 pixels"]),
    (["--width", "0", "--height", "576"], ["--width: must be from 1 to 65535"]),
    (["--width", "[w]", "--height", "576"], ["'[w]'"]),
    (["--width", "720", "--height", "576", "--ratio-50", "median"],
     ["--ratio-50: must be one of percentile, mean, got 'median'"]),
    (["--width", "720", "--height", "576", "--case", "[7]"], ["--case: unknown case '[7]'", "valid choices"]),
    (["--width", "720", "--height", "576", "--instrument", "[scalpel]"], ["'[scalpel]'", "valid choices"]),
])
def test_params_bad_options_are_one_line_errors(args, needles):
    from clinical_cli import assert_one_line_error

    assert_one_line_error(runner.invoke(app, ["params", *args]), *needles)


@pytest.mark.parametrize("content, needles", [
    (bytes(range(256)) * 8, ["not a text CSV", "pass the table.csv"]),
    ("# width=wide,height=576\ncase,instrument,statistic,p2,p25,p50,p75,p98,mean\n",
     ["width='wide'", "fix or delete the line"]),
    ("case,instrument,statistic,p2,p25,p50,p75,p98,mean,n\nA,Total,ratio,0.1,0.2,0.3,0.4,0.5,0.3,many\n",
     ["column 'n' must be a whole number", "'many'"]),
    ("case,instrument,statistic,p2,p25,p50,p75,p98,mean\nA,Total,ratio,0.1,0.2,0.3,0.4,inf,0.3\n",
     ["column 'p98'", "finite"]),
    ("case,instrument,statistic,p2,p25,p50,p75,p98,mean\nA,Total,ratio,0.1,0.2,0.3,0.4,0.5\x00,0.3\n",
     ["column 'p98' must be a number"]),
])
def test_params_unreadable_table_is_a_one_line_error(tmp_path, content, needles):
    from clinical_cli import assert_one_line_error

    table = tmp_path / "[t].csv"
    table.write_bytes(content if isinstance(content, bytes) else content.encode())
    res = runner.invoke(app, ["params", "--width", "720", "--height", "576", "--table", str(table)])
    assert_one_line_error(res, "[t].csv", *needles)


def test_params_table_that_is_a_folder_says_so(tmp_path):
    from clinical_cli import assert_one_line_error

    res = runner.invoke(app, ["params", "--width", "720", "--height", "576", "--table", str(tmp_path)])
    assert_one_line_error(res, "is a folder, not a file")


def test_advice_never_leaves_the_image():
    t = seed_table()
    for w, h in ((1, 1), (720, 576), (65535, 65535)):
        a = recommend_parameters(t, w, h)
        assert a.R_max_px <= a.half_diagonal_px
    with pytest.raises(TableError, match="1 to 65535"):
        recommend_parameters(t, 65536, 576)


@pytest.mark.parametrize("ratio", [0.0, 0.5, 1.0])
def test_tips_at_one_distance_give_no_advice(tmp_path, ratio):
    # every tip at the centre (0), on one circle, or in the corners (1): no r < R fits, so no advice
    from clinical_cli import assert_one_line_error

    table = tmp_path / "t.csv"
    row = ",".join([f"{ratio}"] * 6)
    table.write_text(f"case,instrument,statistic,p2,p25,p50,p75,p98,mean\nA,Total,ratio,{row}\n")
    res = runner.invoke(app, ["params", "--width", "720", "--height", "576", "--table", str(table)])
    assert_one_line_error(res, "has no spread", "ranges are empty")
