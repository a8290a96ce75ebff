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
