"""The shipped default detector on 26 real frames (tests/fixtures/m2cai16-v07): the figures its card records.

The fixture's frames are of v07, the real-trained detector's tuning video (the held-out
v08 is scored in the card, not here: a few MB of frames is what a test may carry). The
figures are those of ``scopepilot track --hold 0`` frame by frame, scored against the
frames' VOC boxes as ``detect-eval`` scores them (vision/tip_metrics.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from track_csv_rows import track_csv_frames
from scopepilot.cli import app
from scopepilot.datasets.voc import read_frame
from scopepilot.vision import REAL_MODEL
from scopepilot.vision.tip_metrics import FrameTips, tip_metrics

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "m2cai16-v07"
EXPECTED = json.loads((FIXTURE / "expected.json").read_text())
CARD = REAL_MODEL.with_suffix(".md")


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    assert REAL_MODEL.is_file(), f"the shipped real-trained detector is missing: {REAL_MODEL}"
    out = tmp_path_factory.mktemp("fixture") / "tips.csv"
    from scopepilot.vision import licence

    licence._ANNOUNCED.clear()  # the notice is once per process: an earlier test may have loaded the model
    res = CliRunner().invoke(app, ["track", str(FIXTURE / "JPEGImages"), "--hold", "0", "--csv", str(out)])
    assert res.exit_code == 0, res.output
    rows = track_csv_frames(out)
    xmls = sorted((FIXTURE / "Annotations").glob("*.xml"))
    frames = []
    for i, xml in enumerate(xmls):
        f = read_frame(xml, FIXTURE / "JPEGImages")
        boxes = np.array([[b.x0, b.y0, b.x1, b.y1] for b in f.boxes if b.cls != "SpecimenBag"], float).reshape(-1, 4)
        tips, fused = rows.get(i, ([], None))
        frames.append(FrameTips(np.array(tips, float).reshape(-1, 2), None if fused is None else np.array(fused),
                                boxes, (f.width / 2, f.height / 2)))
    return tip_metrics(frames), res.output


def test_the_default_is_the_real_trained_detector_and_says_its_licence(scored):
    _, output = scored
    assert "CC BY-NC-SA" in output and "--model rendered" in output  # the one-line notice on first load


@pytest.mark.parametrize("count", list(EXPECTED["counts"]))
def test_the_default_scores_the_fixture_as_its_card_records(scored, count):
    # counts, not shares: on 28 boxes and a handful of tips one box more or less moves a share by 4-15 %;
    # another CPU's int8 kernels may flip a borderline detection, hence two counts of slack
    metrics, _ = scored
    assert metrics.frames == EXPECTED["frames"] and metrics.boxes == EXPECTED["boxes"]
    assert abs(getattr(metrics, count) - EXPECTED["counts"][count]) <= EXPECTED["tolerance_counts"], count


def test_the_card_quotes_the_fixture_figures():
    text = CARD.read_text()
    for figure, share in EXPECTED["shares"].items():
        assert f"{figure} {share:.3f}" in text, figure
