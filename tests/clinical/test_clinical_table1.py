"""Table I shipped as data, and the Table-I CSV format."""

from __future__ import annotations

import csv
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scopepilot.clinical.table1 import (StatsTable, TableError, TableRow, read_table, seed_table,
                                        write_table_csv)


def test_seed_table_has_every_printed_row():
    t = seed_table()
    assert len(t.rows) == 50  # 5 cases x 5 instruments x (px, ratio)
    assert t.cases()[0] == "Cumulative case" and t.cases()[-1] == "Four-instruments case"
    assert t.instruments("One-instrument case")[-1] == "Sub-total"
    assert t.instruments("Cumulative case")[-1] == "Total"
    duck = t.row("Cumulative case", "Duck-jaw forceps", "px")
    assert duck.values() == (116.5, 349.93, 555.04, 693.34, 851.9, 522.8)
    assert t.row("Cumulative case", "Total", "ratio").values() == (0.06, 0.24, 0.38, 0.53, 0.74, 0.38)
    assert t.row("Four-instruments case", "Suction tube", "px").p98 == 901.86
    assert t.row("One-instrument case", "Bipolar forceps", "px").p25 == 175


def test_seed_ratio_rows_are_px_rows_over_half_diagonal_of_1920x1080():
    # DESIGN §11: all 150 printed ratios equal px / 1101.45 after rounding to 2 digits
    t = seed_table()
    d = math.hypot(960, 540)
    px = [r for r in t.rows if r.statistic == "px"]
    checked = 0
    for r in px:
        ratio = t.row(r.case, r.instrument, "ratio")
        for a, b in zip(r.values(), ratio.values()):
            assert round(a / d, 2) == pytest.approx(b, abs=1e-12), (r.case, r.instrument, a, b)
            checked += 1
    assert checked == 150


def _write(tmp_path, text):
    p = tmp_path / "t.csv"
    p.write_text(text)
    return p


def test_read_table_errors_name_field_and_fix(tmp_path):
    with pytest.raises(TableError, match="does not exist"):
        read_table(tmp_path / "missing.csv")
    with pytest.raises(TableError, match=r"missing column\(s\) p98, mean"):
        read_table(_write(tmp_path, "case,instrument,statistic,p2,p25,p50,p75\nA,B,px,1,2,3,4\n"))
    head = "case,instrument,statistic,p2,p25,p50,p75,p98,mean\n"
    with pytest.raises(TableError, match="'statistic' must be 'px' or 'ratio', got 'mm'"):
        read_table(_write(tmp_path, head + "A,B,mm,1,2,3,4,5,3\n"))
    with pytest.raises(TableError, match="data line 2: column 'p50' must be a number, got 'x'"):
        read_table(_write(tmp_path, head + "A,B,px,1,2,x,4,5,3\n"))
    with pytest.raises(TableError, match="must be ≥ 0"):
        read_table(_write(tmp_path, head + "A,B,px,-1,2,3,4,5,3\n"))
    with pytest.raises(TableError, match="no data rows"):
        read_table(_write(tmp_path, head))


finite = st.floats(0, 5000, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["Cumulative case", "One-instrument case"]),
                          st.sampled_from(["a", "b, with comma", "Total"]),
                          st.sampled_from(["px", "ratio"]), st.lists(finite, min_size=6, max_size=6),
                          st.integers(1, 10**6)), min_size=1, max_size=8))
def test_write_read_roundtrip(tmp_path_factory, rows):
    table = StatsTable(rows=[TableRow(case=c, instrument=i, statistic=k, n=n,
                                      **dict(zip(("p2", "p25", "p50", "p75", "p98", "mean"), v)))
                             for c, i, k, v, n in rows], width=720, height=576)
    path = tmp_path_factory.mktemp("rt") / "table.csv"
    write_table_csv(table, path)
    back = read_table(path)
    assert (back.width, back.height) == (720, 576)
    for a, b in zip(table.rows, back.rows):
        tol = 0.005 if a.statistic == "px" else 0.00005  # 2 and 4 decimals written
        assert (a.case, a.instrument, a.statistic, a.n) == (b.case, b.instrument, b.statistic, b.n)
        assert all(abs(x - y) <= tol + 1e-9 for x, y in zip(a.values(), b.values()))
    with path.open() as f:
        assert next(f).startswith("# width=720,height=576")
        assert next(csv.reader(f))[-1] == "n"
