"""EndoVis'15 training labels: the table against an independent computation; ids missing."""

from __future__ import annotations

import json
import math
from collections import Counter

import numpy as np
import pytest
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.clinical.engine import EngineConfig, run_units
from scopepilot.clinical.sources import discover, read_unit
from scopepilot.clinical.statistics import compute_table
from scopepilot.clinical.table1 import read_table

NAMES = {"tool1": "right clasper", "tool2": "left clasper"}


def _independent(endovis_dir):
    """Straight from the JSON: (distance px, id, HeadPoints in frame) for labelled frames."""
    out = []
    for f in sorted((endovis_dir / "train_labels").glob("*.json")):
        for entry in json.loads(f.read_text()):
            heads = [a for a in entry["annotations"] if a["class"] == "HeadPoint"]
            out += [(math.hypot(a["x"] - 360, a["y"] - 288), a["id"], len(heads)) for a in heads]
    return out


def test_endovis_table_matches_independent_computation(endovis_dir):
    units = discover(endovis_dir)
    assert [u.name for u in units] == [f"train_labels/train{i}_labels.json" for i in range(1, 5)]
    result = run_units(units, EngineConfig(workers=1))
    table = compute_table(result.records)
    flat = _independent(endovis_dir)
    assert len(flat) == 1147
    assert (table.width, table.height) == (720, 576)
    for case, k in [("Cumulative case", None), ("One-instrument case", 1), ("Two-instruments case", 2)]:
        for tool, inst in [*NAMES.items(), (None, "Total" if k is None else "Sub-total")]:
            ds = [d for d, i, n in flat if (k is None or n == k) and (tool is None or i == tool)]
            if not ds:
                assert inst not in table.instruments(case)
                continue
            row = table.row(case, inst, "px")
            assert row.n == len(ds)
            np.testing.assert_allclose(row.values(), [*np.percentile(ds, [2, 25, 50, 75, 98]),
                                                      np.mean(ds)], rtol=1e-12)
    assert table.cases() == ["Cumulative case", "One-instrument case", "Two-instruments case"]
    # the labelled numbers of this data set (regression guard on the reading rules)
    total = table.row("Cumulative case", "Total", "px")
    assert total.p50 == pytest.approx(135.72, abs=0.005)
    notes = Counter()
    for r in result.records:
        notes.update(r.notes)
    assert notes["unlabelled_frames"] == 3539
    assert notes["labelled_frames_without_headpoint"] == 4
    assert notes["frames_with_duplicate_id"] == 1  # train2: two tool1 HeadPoints in one frame
    assert notes["headpoints_without_id"] == 0
    assert sum(r.n_frames for r in result.records) == 940


def test_annotations_without_id_go_to_unknown_and_are_counted(tmp_path):
    frames = [
        {"class": "image", "filename": "x/img_000001_raw.png", "annotations": []},
        {"class": "image", "filename": "x/img_000002_raw.png", "annotations": [
            {"class": "HeadPoint", "x": 360.0, "y": 288.0},                      # no id
            {"class": "HeadPoint", "id": "tool3", "x": 460.0, "y": 288.0},
            {"class": "ShaftPoint", "x": 1.0, "y": 2.0}]},                        # no id
        {"class": "image", "filename": "x/img_000003_raw.png", "annotations": [
            {"class": "HeadPoint", "id": "", "x": 360.0, "y": 388.0}]},           # empty id
    ]
    (tmp_path / "seq_labels.json").write_text(json.dumps(frames))
    (unit,) = discover(tmp_path / "seq_labels.json")
    rec = read_unit(unit)
    assert rec.notes["headpoints_without_id"] == 2
    assert rec.notes["annotations_without_id"] == 3
    assert rec.notes["unlabelled_frames"] == 1
    assert rec.class_names[-1] == "unknown"
    assert list(rec.class_labels()) == ["unknown", "right scissor", "unknown"]
    assert list(rec.frame) == [2, 2, 3] and list(rec.n_in_frame) == [2, 2, 1]
    t = compute_table([rec])
    assert t.row("One-instrument case", "unknown", "px").values() == (100.0,) * 6


def test_stats_cli_on_endovis_writes_table_and_resumes(endovis_dir, tmp_path):
    runner = CliRunner()
    out = tmp_path / "run"
    res = runner.invoke(app, ["stats", str(endovis_dir), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "4 video(s) (0 from cache), 940 frames, 1147 tips" in res.output
    assert "headpoints without id: 0" in res.output
    for name in ("table.csv", "table.md", "params.txt", "params.json", "report.json",
                 "positions_cumulative.png", "distance_2-instruments.png"):
        assert (out / name).is_file(), name
    table = read_table(out / "table.csv")
    assert table.row("Cumulative case", "Total", "px").n == 1147
    md = (out / "table.md").read_text()
    assert "numpy `linear`" in md and "| Cumulative case | right clasper (px) | 937 |" in md
    report = json.loads((out / "report.json").read_text())
    assert report["frames_by_count"] == {"0": 4, "1": 725, "2": 211}  # the duplicate frame has 2
    # params reads the table stats wrote
    res2 = runner.invoke(app, ["params", "--width", "1920", "--height", "1080",
                               "--table", str(out / "table.csv")])
    ratio = table.row("Cumulative case", "Total", "ratio")
    assert f"{ratio.p2 * math.hypot(960, 540):.2f} px <= r" in res2.output
    first = (out / "table.csv").read_text()
    again = runner.invoke(app, ["stats", str(endovis_dir), "--out", str(out), "--workers", "1"])
    assert "4 video(s) (4 from cache), 940 frames, 1147 tips" in again.output
    assert (out / "table.csv").read_text() == first  # resumed run: same table, nothing doubled
