"""``detect-eval`` on a real-style YOLO set: class-agnostic AP50 and the tips of ``track --hold 0``.

The set is generated (frames of different sizes, a class kept in the set but no instrument,
a frame without labels, one of bare tissue) and scored with the synthetic detector; the tip
figures are checked against the CSV that ``scopepilot track --hold 0`` writes on the same
frames, recounted here from the definitions.
"""

import json
import math
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from track_csv_rows import track_csv_frames
from scopepilot.cli import app
from scopepilot.vision import SYNTHETIC_MODEL, AlgorithmBConfig, Detection, OnnxDetector
from scopepilot.vision.bootstrap import TIP_FIGURES
from scopepilot.vision.evaluation import evaluate_class_agnostic, evaluate_detector
from scopepilot.vision.synthetic import render_frame

NAMES = ("grasper", "scissors", "SpecimenBag")
#: frame sizes (w, h) px: labels are normalised to each frame's own size
SIZES = [(640, 480), (512, 384), (800, 448), (640, 480), (512, 384), (640, 480), (480, 360)]
BAG_FRAME = 4  # its first instrument is labelled SpecimenBag: no instrument once excluded
UNLABELLED_FRAME = 5  # no label file: every tip found there is false
MISSED_FRAME = 6  # bare tissue labelled with an instrument: a frame with instruments but no tip
runner = CliRunner()


def write_real_style_set(root: Path) -> Path:
    """A YOLO set in the layout of the real one: ``data.yaml``, ``images/test``, ``labels/test``."""
    (root / "images" / "test").mkdir(parents=True)
    (root / "labels" / "test").mkdir(parents=True)
    for i, (w, h) in enumerate(SIZES):
        fr = render_frame(7_000_000 + i, width=w, height=h, n_instruments=2 + i % 2)
        if i == MISSED_FRAME:  # the labels of a rendered frame over flat tissue: nothing to find
            fr.image[:] = (50, 60, 150)
        cv2.imwrite(str(root / "images" / "test" / f"f{i:02d}.png"), fr.image)
        if i == UNLABELLED_FRAME:
            continue
        rows = []
        for k, t in enumerate(fr.instruments):
            cls = 2 if (i == BAG_FRAME and k == 0) else t.class_id
            rows.append(f"{cls} {t.box[0] / w:.6f} {t.box[1] / h:.6f} {t.box[2] / w:.6f} {t.box[3] / h:.6f}")
        (root / "labels" / "test" / f"f{i:02d}.txt").write_text("\n".join(rows) + "\n")
    names = "\n".join(f"  {i}: {n}" for i, n in enumerate(NAMES))
    data = root / "data.yaml"
    data.write_text(f"path: {root}\ntrain: images/test\nval: images/test\ntest: images/test\nnames:\n{names}\n")
    return data


def instrument_boxes(root: Path, i: int, excluded=("SpecimenBag",)) -> list[tuple[float, float, float, float]]:
    """Frame ``i``'s boxes (px) from its label file, read here independently of scopepilot."""
    lab = root / "labels" / "test" / f"f{i:02d}.txt"
    w, h = SIZES[i]
    boxes = []
    for line in (lab.read_text().split("\n") if lab.exists() else []):
        if line.strip():
            c, cx, cy, bw, bh = (float(x) for x in line.split())
            if NAMES[int(c)] not in excluded:
                boxes.append(((cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h))
    return boxes


def recount(tips, boxes, fused, centre) -> dict[str, int]:
    """The figures of one frame, from their definitions, in plain Python."""
    inside = [[b[0] <= u <= b[2] and b[1] <= v <= b[3] for b in boxes] for u, v in tips]
    centres = [((b[0] + b[2]) / 2, (b[1] + b[3]) / 2) for b in boxes]
    pairs = sorted((math.dist(t, centres[m]), k, m) for k, t in enumerate(tips) for m in range(len(boxes)) if inside[k][m])
    tips_used, boxes_used = set(), set()
    for _, k, m in pairs:  # nearest box centre first; ties in tip, then box order
        if k not in tips_used and m not in boxes_used:
            tips_used.add(k)
            boxes_used.add(m)
    out = {"boxes": len(boxes), "tips": len(tips), "boxes_with_tip": len(boxes_used),
           "tips_in_box": sum(any(r) for r in inside), "compared": 0, "nearer": 0}
    if boxes and fused is not None:
        c = (sum(x for x, _ in centres) / len(centres), sum(y for _, y in centres) / len(centres))
        out["compared"], out["nearer"] = 1, int(math.dist(fused, c) < math.dist(centre, c))
    return out


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """The set, ``track --hold 0``'s CSV on its frames, and ``detect-eval``'s JSON and output."""
    root = tmp_path_factory.mktemp("real")
    data = write_real_style_set(root)
    res = runner.invoke(app, ["track", str(root / "images" / "test"), "--hold", "0", "--csv", str(root / "tips.csv"),
                              "--model", str(SYNTHETIC_MODEL)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--split", "test", "--model", str(SYNTHETIC_MODEL),
                              "--exclude-classes", "SpecimenBag", "--json", str(root / "eval.json")])
    assert res.exit_code == 0, res.output
    return root, data, track_csv_frames(root / "tips.csv"), json.loads((root / "eval.json").read_text()), res.output


def test_tip_figures_are_those_of_the_track_csv(scored):
    root, _, frames, report, _ = scored
    totals = defaultdict(int)
    for i, (w, h) in enumerate(SIZES):
        tips, fused = frames[i]
        for k, v in recount(tips, instrument_boxes(root, i), fused, (w / 2, h / 2)).items():
            totals[k] += v
    with_instruments = [i for i in range(len(SIZES)) if instrument_boxes(root, i)]
    no_tip = sum(1 for i in with_instruments if not frames[i][0])
    p = report["pipeline"]
    assert (report["frames"], p["frames"]) == (len(SIZES), len(SIZES))
    assert (p["boxes"], p["tips"], p["boxes_with_tip"], p["tips_in_box"]) == \
        (totals["boxes"], totals["tips"], totals["boxes_with_tip"], totals["tips_in_box"])
    assert (p["frames_with_instruments"], p["frames_with_instruments_no_tip"]) == (len(with_instruments), no_tip)
    assert (p["frames_fused_compared"], p["frames_fused_nearer"]) == (totals["compared"], totals["nearer"])
    assert p["instrument_recall"] == pytest.approx(totals["boxes_with_tip"] / totals["boxes"])
    assert p["tip_precision"] == pytest.approx(totals["tips_in_box"] / totals["tips"])
    assert p["false_tips_per_frame"] == pytest.approx((totals["tips"] - totals["tips_in_box"]) / len(SIZES))
    assert p["fused_nearer_share"] == pytest.approx(totals["nearer"] / totals["compared"])
    assert p["settings"]["hold_s"] == 0.0 and p["settings"]["conf"] == 0.25
    assert report["nms_iou"] == p["settings"]["iou"] == 0.7  # the file carries none: Ultralytics' default
    assert p["settings"]["algorithm_b"] == AlgorithmBConfig().model_dump(mode="json")  # nor an Algorithm B setting: the seed's
    assert p["settings"]["score"] == "max"  # nor a box score: the best class's, as Ultralytics


def test_tip_figures_count_what_the_labels_say(scored):
    root, _, frames, report, _ = scored
    p = report["pipeline"]
    # the SpecimenBag box is no instrument box; the unlabelled frame has none
    labelled = sum(2 + i % 2 for i in range(len(SIZES)) if i != UNLABELLED_FRAME)
    assert p["boxes"] == labelled - 1 == report["boxes"]
    assert p["frames_with_instruments"] == len(SIZES) - 1
    # on flat tissue nothing is found: its boxes hold no tip and it has no fused point to compare
    assert frames[MISSED_FRAME] == ([], None)
    assert (p["frames_with_instruments_no_tip"], p["frames_with_instruments_no_tip_on_instrument"]) == (1, 1)
    assert p["boxes_with_tip"] <= p["boxes"] - (2 + MISSED_FRAME % 2)
    assert p["frames_fused_compared"] <= p["frames_with_instruments"] - 1
    # the tips found on the unlabelled frame's instruments are false tips (the detector finds them)
    unlabelled_tips = len(frames[UNLABELLED_FRAME][0])
    assert unlabelled_tips >= 2 and p["false_tips"] >= unlabelled_tips
    # and the tip on the instrument labelled SpecimenBag: with that class kept, it is inside a box
    bag_tips, bag_fused = frames[BAG_FRAME]
    w, h = SIZES[BAG_FRAME]
    kept = recount(bag_tips, instrument_boxes(root, BAG_FRAME, excluded=()), bag_fused, (w / 2, h / 2))
    dropped = recount(bag_tips, instrument_boxes(root, BAG_FRAME), bag_fused, (w / 2, h / 2))
    assert kept["tips_in_box"] > dropped["tips_in_box"]
    # the synthetic detector finds these instruments: most boxes hold a tip, the fused point helps
    assert p["boxes_with_tip"] >= 0.8 * (p["boxes"] - (2 + MISSED_FRAME % 2)) and p["fused_nearer_share"] >= 0.6


def test_printed_table_shows_the_json_figures(scored):
    _, _, _, report, output = scored
    p, a = report["pipeline"], report["class_agnostic"]
    text = " ".join(output.split())
    for counts in (f"{p['boxes_with_tip']}/{p['boxes']}", f"{p['tips_in_box']}/{p['tips']}",
                   f"{p['false_tips']}/{p['frames']}", f"{p['frames_fused_nearer']}/{p['frames_fused_compared']}"):
        assert counts in text
    assert f"{p['instrument_recall']:.3f}" in text and f"{p['tip_precision']:.3f}" in text
    assert f"class-agnostic AP50 {a['AP50']:.3f}" in text and "excluded: SpecimenBag" in text
    # the per-class figures stay, first, as before
    assert "mAP50 by class: grasper" in text and report["detection"]["mAP50"] > 0


class _OneClass:
    """The class-agnostic detector with every detection renamed class 0: the per-class path then
    scores the one-class AP, against labels rewritten the same way."""

    class_names = ("instrument",)

    def __init__(self, detector):
        self.detector = detector

    def detect(self, image):
        return [Detection(d.u, d.v, d.w, d.h, d.confidence, 0, "instrument") for d in self.detector.detect(image)]


def test_class_agnostic_ap50_is_the_one_class_ap_of_relabelled_data(scored, tmp_path):
    root, data, _, report, _ = scored
    one = tmp_path / "one"
    (one / "labels" / "test").mkdir(parents=True)
    (one / "images").symlink_to(root / "images")
    for lab in (root / "labels" / "test").glob("*.txt"):
        rows = [r.split() for r in lab.read_text().split("\n") if r.strip()]
        (one / "labels" / "test" / lab.name).write_text(
            "".join(" ".join(["0", *r[1:]]) + "\n" for r in rows if NAMES[int(r[0])] != "SpecimenBag"))
    (one / "data.yaml").write_text(f"path: {one}\ntest: images/test\nnames:\n  0: instrument\n")
    det = OnnxDetector(SYNTHETIC_MODEL, conf=0.001, iou=0.7, agnostic=True)
    expected = evaluate_detector(_OneClass(det), one / "data.yaml", "test")
    a = report["class_agnostic"]
    assert a["AP50"] == pytest.approx(expected.map50, abs=1e-9)
    assert a["AP50-95"] == pytest.approx(expected.map50_95, abs=1e-9)
    assert a["boxes"] == expected.n_labels == report["pipeline"]["boxes"]
    assert a["excluded_classes"] == ["SpecimenBag"]
    assert report["detection"]["mAP50_by_class"].keys() == {"grasper", "scissors", "2"}  # the model names two classes


class _Listed:
    """A detector that returns fixed boxes, whatever the frame."""

    class_names = NAMES

    def __init__(self, *dets):
        self.dets = list(dets)

    def detect(self, image):
        return self.dets


def test_class_agnostic_matching_ignores_the_class_and_drops_the_excluded(tmp_path):
    (tmp_path / "images" / "val").mkdir(parents=True)
    (tmp_path / "labels" / "val").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "images" / "val" / "a.png"), np.zeros((100, 200, 3), np.uint8))
    # a grasper on the left, a specimen bag on the right (px: 20..60 × 20..60, 120..180 × 20..80)
    (tmp_path / "labels" / "val" / "a.txt").write_text("0 0.2 0.4 0.2 0.4\n2 0.75 0.5 0.3 0.6\n")
    data = tmp_path / "data.yaml"
    data.write_text(f"path: {tmp_path}\nval: images/val\nnames: {list(NAMES)}\n")
    wrong_class = Detection.from_xyxy(20, 20, 60, 60, 0.9, 1, "scissors")  # the grasper, named scissors
    bag = Detection.from_xyxy(120, 20, 180, 80, 0.8, 2, "SpecimenBag")
    det = _Listed(wrong_class, bag)
    assert evaluate_detector(det, data).class_map50 == pytest.approx({0: 0.0, 2: 0.995}, abs=1e-3)
    every = evaluate_class_agnostic(det, data)  # both boxes found, whatever their class
    assert (every.map50, every.n_labels) == (pytest.approx(0.995, abs=1e-3), 2)
    instruments = evaluate_class_agnostic(det, data, exclude_classes=["specimenbag"])  # names are case-insensitive
    assert (instruments.map50, instruments.n_labels) == (pytest.approx(0.995, abs=1e-3), 1)
    # a confident box on nothing ranks first and halves the precision at full recall
    ghost = Detection.from_xyxy(100, 0, 110, 10, 0.95, 0, "grasper")
    assert evaluate_class_agnostic(_Listed(ghost, wrong_class), data, exclude_classes=["SpecimenBag"]).map50 \
        == pytest.approx(0.5, abs=0.01)


def test_bad_exclude_class_and_json_over_the_data_are_one_line_errors(scored):
    _, data, _, _, _ = scored
    before = data.read_text()
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--split", "test", "--model", str(SYNTHETIC_MODEL),
                              "--exclude-classes", "Bag"])
    assert res.exit_code == 2 and "--exclude-classes: 'Bag' is no class" in " ".join(res.output.split())
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--model", str(SYNTHETIC_MODEL), "--json", str(data)])
    assert res.exit_code == 2 and "is the input" in " ".join(res.output.split())
    assert data.read_text() == before


def test_ids_select_classes_and_the_config_cannot_hold_tips(scored, tmp_path):
    root, data, _, report, _ = scored
    cfg = tmp_path / "c.yaml"
    cfg.write_text("tracks: {hold_s: 0.3, merge_px: 0}\n")
    out = tmp_path / "e.json"
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--split", "test", "--model", str(SYNTHETIC_MODEL),
                              "--exclude-classes", "2", "--config", str(cfg), "--json", str(out)])
    assert res.exit_code == 0, res.output
    again = json.loads(out.read_text())
    assert again["class_agnostic"]["excluded_classes"] == ["SpecimenBag"]
    assert (again["pipeline"]["settings"]["hold_s"], again["pipeline"]["settings"]["merge_px"]) == (0.0, 0.0)
    # merging changes only the fused point; the tips are the CSV's rows either way
    for k in ("tips", "boxes", "boxes_with_tip", "tips_in_box"):
        assert again["pipeline"][k] == report["pipeline"][k]


def test_the_tip_figures_run_the_score_given_and_record_it(scored, tmp_path):
    """``detect-eval --score any`` scores the tips ``track --score any`` writes, and says so in its JSON."""
    root, data, _, plain, _ = scored

    def tips_of(*score):
        csv = tmp_path / f"tips{len(score)}.csv"
        res = runner.invoke(app, ["track", str(root / "images" / "test"), "--hold", "0", "--csv", str(csv), "--conf", "0.5",
                                  "--model", str(SYNTHETIC_MODEL), *score])
        assert res.exit_code == 0, res.output
        return sum(len(tips) for tips, _ in track_csv_frames(csv).values())

    out = tmp_path / "any.json"
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--split", "test", "--model", str(SYNTHETIC_MODEL),
                              "--exclude-classes", "SpecimenBag", "--track-conf", "0.5", "--score", "any", "--json", str(out)])
    assert res.exit_code == 0, res.output
    p = json.loads(out.read_text())["pipeline"]
    assert p["settings"]["score"] == "any" and plain["pipeline"]["settings"]["score"] == "max"
    assert p["tips"] == tips_of("--score", "any") != tips_of()  # the split boxes of this set pass 0.5 only under 'any'


def _figures(report: dict) -> dict[str, float]:
    """The figures that get intervals, read from a detect-eval JSON."""
    return {"mAP50": report["detection"]["mAP50"], "class_agnostic_AP50": report["class_agnostic"]["AP50"],
            **{k: report["pipeline"][k] for k in TIP_FIGURES}}


def test_intervals_surround_every_figure(scored, tmp_path):
    root, data, _, report, output = scored
    # 7 frames, 10-frame blocks: one block is the whole split, so each interval is its figure
    assert report["intervals"]["resamples"] == 1000 and report["intervals"]["block_frames"] == 10
    for k, v in _figures(report).items():
        assert report["intervals"][k] == [pytest.approx(v), pytest.approx(v)], k
    assert "95% intervals (moving-block bootstrap, 1000 resamples of 10-frame blocks" in " ".join(output.split())
    out = tmp_path / "single.json"
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--split", "test", "--model", str(SYNTHETIC_MODEL),
                              "--exclude-classes", "SpecimenBag", "--block-frames", "1", "--intervals", "300", "--json", str(out)])
    assert res.exit_code == 0, res.output
    single = json.loads(out.read_text())
    assert _figures(single) == _figures(report)  # the figures do not depend on the resampling
    lo, hi = single["intervals"]["instrument_recall"]
    assert lo < report["pipeline"]["instrument_recall"] < hi  # frames resampled one by one: a real spread
    res = runner.invoke(app, ["detect-eval", "--data", str(data), "--split", "test", "--model", str(SYNTHETIC_MODEL),
                              "--intervals", "0", "--json", str(out)])
    assert res.exit_code == 0 and json.loads(out.read_text())["intervals"] is None and "intervals (" not in res.output


def test_against_scores_both_models_on_the_same_frames(scored, tmp_path):
    root, data, _, report, _ = scored
    common = ["detect-eval", "--data", str(data), "--split", "test", "--exclude-classes", "SpecimenBag", "--block-frames", "1",
              "--intervals", "300"]
    res = runner.invoke(app, [*common, "--model", str(SYNTHETIC_MODEL), "--against", "rendered", "--json", str(tmp_path / "vs.json")])
    assert res.exit_code == 0, res.output
    vs = json.loads((tmp_path / "vs.json").read_text())
    res = runner.invoke(app, [*common, "--model", "rendered", "--json", str(tmp_path / "rendered.json")])
    assert res.exit_code == 0, res.output
    alone, mine = _figures(json.loads((tmp_path / "rendered.json").read_text())), _figures(vs)
    other = vs["against"]
    assert Path(other["model"]).name == "scopepilot-nano.onnx"
    assert other["figures"] == pytest.approx(alone)  # the other model scored as it is scored alone
    assert mine == pytest.approx(_figures(report))
    for k in mine:
        assert other["difference"][k] == pytest.approx(mine[k] - alone[k]), k
        lo, hi = other["difference_intervals"][k]
        assert lo <= other["difference"][k] + 1e-9 and other["difference"][k] <= hi + 1e-9, k
    # a model against itself: no difference, in any resample
    res = runner.invoke(app, [*common, "--model", str(SYNTHETIC_MODEL), "--against", str(SYNTHETIC_MODEL), "--json",
                              str(tmp_path / "self.json")])
    assert res.exit_code == 0, res.output
    same = json.loads((tmp_path / "self.json").read_text())["against"]
    assert all(v == 0 for v in same["difference"].values())
    assert all(same["difference_intervals"][k] == [0, 0] for k in mine)
    assert "against scopepilot-nano-synthetic.onnx, the same 7 frames" in " ".join(res.output.split())


def _one_line_error(res, needle: str) -> None:
    """Exit 2 with one ``error:`` line on stderr holding ``needle``, before any figure is printed.

    The set's SpecimenBag class gives a warning line that the synthetic model lacks it; that one may stand beside.
    """
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith(("detect-eval ", "warning: data classes"))]
    assert res.exit_code == 2 and isinstance(res.exception, SystemExit), res.output
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], res.stderr
    assert "mAP50" not in res.stdout


def test_against_needs_two_onnx_files_that_load(scored, tmp_path):
    _, data, _, _, _ = scored
    pt = tmp_path / "w.pt"
    pt.write_bytes(b"not a checkpoint")
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"not a model")
    for against, message in ((str(pt), "--against: both models must be .onnx files"),
                             (str(tmp_path / "none.onnx"), "--against: model file"),
                             (str(broken), "--against: ")):  # named as --against, and before the first model is scored
        _one_line_error(runner.invoke(app, ["detect-eval", "--data", str(data), "--model", str(SYNTHETIC_MODEL),
                                            "--against", against]), message)


def test_json_over_the_against_model_is_refused_before_the_work(scored, tmp_path):
    _, data, _, _, _ = scored
    other = tmp_path / "other.onnx"
    other.write_bytes(SYNTHETIC_MODEL.read_bytes())
    _one_line_error(runner.invoke(app, ["detect-eval", "--data", str(data), "--model", str(SYNTHETIC_MODEL), "--against",
                                        str(other), "--json", str(other)]), "--json")
    assert other.read_bytes() == SYNTHETIC_MODEL.read_bytes()  # the input is untouched


def test_a_split_the_data_file_lacks_is_named_before_any_work(scored):
    _, data, _, _, _ = scored
    _one_line_error(runner.invoke(app, ["detect-eval", "--data", str(data), "--model", str(SYNTHETIC_MODEL), "--split", "v09"]),
                    "--split: data file")
