"""Fitting Algorithm B on real-style frames: ``algorithm_b_fit`` and ``scopepilot fit-algorithm-b``.

The data set is generated with a known answer: red tissue, grey bars boxed as instruments
(some with a glint on them), and large glints on the tissue, each covering more of a box
than a bar does. A gray threshold takes a glint for metal, and no instrument share tells a
glint box from a bar box, so only the glint rejection separates them: the fit must choose
it, keep every bar and reject every glint box.
"""

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.vision.algorithm_b import AlgorithmBConfig
from scopepilot.vision.algorithm_b_fit import (
    NEG_MARGIN_PX, Measured, choose_thresholds, collect_samples, evaluate, fit, glint_mask, place_negatives,
)

runner = CliRunner()
W, H = 320, 240
BOX = (64, 48)  # instrument box size, px
BAR = (50, 18)  # grey bar in it: 900 px, 29 % of the box
GLINT_R = 16  # a glint on tissue: ≈ 1130 px with its fringe, 37 % of a box


def _glint(img, centre, radius):
    cv2.circle(img, centre, radius + 2, (200, 205, 250), -1)  # pale pink fringe
    cv2.circle(img, centre, radius, (252, 252, 252), -1)


def _frame(rng):
    """One frame and its instrument boxes (xyxy px): two bars on the left half, two glints on the right."""
    img = np.empty((H, W, 3), np.uint8)
    img[:] = (60, 60, 180)
    img = np.clip(img.astype(int) + rng.integers(-8, 9, (H, W, 1)), 0, 255).astype(np.uint8)
    boxes = []
    for k, y in enumerate((20, 140)):
        x = int(rng.integers(8, 60))
        bx, by = x + int(rng.integers(2, BOX[0] - BAR[0] - 2)), y + int(rng.integers(2, BOX[1] - BAR[1] - 2))
        img[by:by + BAR[1], bx:bx + BAR[0]] = (118 + k * 20, 120 + k * 20, 126 + k * 20)
        if rng.random() < 0.5:
            _glint(img, (bx + int(rng.integers(8, BAR[0] - 8)), by + BAR[1] // 2), 4)
        boxes.append((x, y, x + BOX[0], y + BOX[1]))
    for y in (60, 170):
        _glint(img, (int(rng.integers(220, 290)), y + int(rng.integers(-10, 10))), GLINT_R)
    return img, boxes


def write_set(root: Path, frames: dict[str, int], seed: int = 0) -> Path:
    """A YOLO set (``data.yaml``, ``images/<split>/*.png``, ``labels/<split>/*.txt``) of :func:`_frame`s."""
    rng = np.random.default_rng(seed)
    for split, n in frames.items():
        (root / "images" / split).mkdir(parents=True)
        (root / "labels" / split).mkdir(parents=True)
        for i in range(n):
            img, boxes = _frame(rng)
            cv2.imwrite(str(root / "images" / split / f"f{i:03d}.png"), img)
            rows = [f"0 {(a + c) / 2 / W:.6f} {(b + d) / 2 / H:.6f} {(c - a) / W:.6f} {(d - b) / H:.6f}" for a, b, c, d in boxes]
            (root / "labels" / split / f"f{i:03d}.txt").write_text("\n".join(rows) + "\n")
    data = root / "data.yaml"
    data.write_text(yaml.safe_dump({"path": str(root), **{s: f"images/{s}" for s in frames}, "names": {0: "Grasper"}}))
    return data


@pytest.fixture(scope="module")
def bars(tmp_path_factory) -> Path:
    return write_set(tmp_path_factory.mktemp("bars"), {"train": 12, "val": 6})


def test_negatives_lie_on_tissue_away_from_the_boxes_and_hold_glints(bars):
    s = collect_samples(bars, "train")
    assert s.frames == 12 and len(s.positives) == 24 and s.negatives_placed == 24 and s.negatives_not_placed == 0
    rng = np.random.default_rng(0)
    img, boxes = _frame(rng)
    for x0, y0, x1, y1 in place_negatives(img, np.array(boxes, float), np.random.default_rng(1)):
        assert (x1 - x0, y1 - y0) == BOX  # the size of an instrument box
        for a, b, c, d in boxes:  # at least NEG_MARGIN_PX from every instrument box
            assert x0 >= c + NEG_MARGIN_PX or x1 <= a - NEG_MARGIN_PX or y0 >= d + NEG_MARGIN_PX or y1 <= b - NEG_MARGIN_PX
        assert glint_mask(img[y0:y1, x0:x1]).sum() > 0.5 * math.pi * GLINT_R ** 2  # most of a glint inside
    assert all(n.glint_px > 0 for n in s.negatives)


def test_fit_recovers_the_glint_rejection_that_separates_bars_from_glints(bars):
    train = collect_samples(bars, "train")
    result = fit(train)
    cfg = result.cfg
    assert cfg.glint_reject and cfg.min_share > 0
    f = result.figures
    assert f["positive_keep"] == 1.0 and f["negative_reject"] == 1.0
    assert f["barycenter_on_non_tissue"] == 1.0  # every barycenter on a bar
    # without the glint rejection nothing separates them: the best such setting keeps the bars
    # and lets most glint boxes through
    no_glint = [t for t in result.stage2 if not t.cfg.glint_reject]
    assert no_glint and max(t.negative_reject for t in no_glint) < 0.5
    checked = evaluate(collect_samples(bars, "val"), cfg)  # frames the fit never saw
    assert checked["positive_keep"] >= 0.9 and checked["negative_reject"] >= 0.9
    assert checked["barycenter_offset_px"]["p90"] < 30  # bars lie off their box's centre by design


def test_a_sample_gives_what_the_frame_gives():
    """The fit runs Algorithm B on cut-out boxes: the same tips as on the whole frame, shifted."""
    from scopepilot.vision.algorithm_b import locate_tip
    from scopepilot.vision.algorithm_b_fit import cut_sample
    from scopepilot.vision.detection import Detection

    img, boxes = _frame(np.random.default_rng(5))
    for box in [*boxes, (-10.5, 100.2, 40.7, 150.9), (250.3, 180.0, 330.0, 250.0)]:  # two cut by the frame's edge
        s = cut_sample(img, box, True, "f", "Grasper")
        x0, y0 = max(0, int(np.floor(box[0]))), max(0, int(np.floor(box[1])))
        det = Detection((box[0] + box[2]) / 2, (box[1] + box[3]) / 2, box[2] - box[0], box[3] - box[1], 1.0, 0, "Grasper")
        for cfg in (AlgorithmBConfig(), AlgorithmBConfig.real()):
            a, b = locate_tip(img, det, cfg), locate_tip(s.crop, s.det, cfg, frame_s=s.frame_s)
            assert (b.u + x0, b.v + y0) == (pytest.approx(a.u), pytest.approx(a.v))
            assert (b.share, b.glint_share, b.rejected) == (pytest.approx(a.share), pytest.approx(a.glint_share), a.rejected)


def _measured(share, glint):
    n = len(share)
    z = np.zeros(n)
    return Measured(np.asarray(share, float), np.asarray(glint, float), z, z, z.astype(bool), z.astype(bool),
                    z.astype(bool), z.astype(bool))


def test_choose_thresholds_keeps_the_asked_share_of_positives():
    pos = _measured(np.linspace(0.01, 1.0, 100), np.zeros(100))
    neg = _measured([0.005, 0.02, 0.03, 0.5], [0, 0, 0, 0.9])
    t, g = choose_thresholds(pos, neg, glint_reject=False, keep=0.98)
    assert t == pytest.approx(0.03) and g == 1.0  # the 98th largest of 100 positives: keeps exactly 98
    assert np.sum(pos.share >= t) == 98
    t, g = choose_thresholds(pos, neg, glint_reject=True, keep=0.98)
    assert g < 0.9  # the glint rule takes the fourth negative, which the share rule cannot


def test_fit_algorithm_b_cli_writes_a_track_config_and_its_figures(bars, tmp_path):
    from scopepilot.cli.track import _load_config, _parameters

    out = tmp_path / "perception.yaml"
    res = runner.invoke(app, ["fit-algorithm-b", "--data", str(bars), "--split", "train", "--check", "val", "--out", str(out)])
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert text.startswith("# Algorithm B fitted on real frames: scopepilot fit-algorithm-b")
    assert "# train: 24/24 positives with a tip (100.0 %), 24/24 negatives rejected (100.0 %" in text
    assert "# val: " in text and "positives with a tip" in text.split("# val: ")[1]
    perception, _, _ = _parameters(_load_config(out), out, False, {}, None)  # what `track --config` builds
    report = json.loads((tmp_path / "perception.fit.json").read_text())
    assert perception.algorithm_b == AlgorithmBConfig.model_validate(report["algorithm_b"])
    assert perception.algorithm_b.glint_reject
    assert report["fit"]["positives"] == 24 and report["checks"]["val"]["positives"] == 12
    assert report["baselines"]["default"]["negative_reject"] == 0.0  # the seed's setting rejects nothing
    assert len(report["stage1"]) == 135 and report["stage2"]


@pytest.mark.parametrize("args, message", [
    (["--data", "{missing}"], "--data: data file"),
    (["--data", "{bad_yaml}"], "--data {bad_yaml}:"),
    (["--data", "{data}", "--split", "test"], "no 'test' split"),
    (["--data", "{data}", "--check", "train"], "--check: 'train' is the split the fit chooses on"),
    (["--data", "{data}", "--keep", "0"], "--keep: must be a share in (0, 1]"),
    (["--data", "{data}", "--keep", "nan"], "--keep: must be a share in (0, 1]"),
    (["--data", "{data}", "--out", "{data}"], "is the input"),
    (["--data", "{data}", "--out", "{folder}"], "is a folder"),
    (["--data", "{data}", "--json", "{out}"], "is the input"),
    (["--data", "{empty}"], "has no instrument box"),
])
def test_bad_input_is_one_line(bars, tmp_path, args, message):
    before = bars.read_bytes()
    bad = tmp_path / "bad.yaml"
    bad.write_text("path: [unclosed\n")
    empty_root = tmp_path / "empty"
    (empty_root / "images" / "train").mkdir(parents=True)
    cv2.imwrite(str(empty_root / "images" / "train" / "a.png"), np.zeros((20, 20, 3), np.uint8))
    (empty_root / "data.yaml").write_text(yaml.safe_dump({"path": str(empty_root), "train": "images/train", "names": ["Grasper"]}))
    paths = {"missing": tmp_path / "nope.yaml", "bad_yaml": bad, "data": bars, "folder": tmp_path,
             "out": tmp_path / "p.yaml", "empty": empty_root / "data.yaml"}
    args = [a.format(**paths) for a in args]
    if "--out" not in args:
        args += ["--out", str(paths["out"])]
    res = runner.invoke(app, ["fit-algorithm-b", "--max-frames", "2", *args])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2, res.output
    assert lines[-1].startswith("error:") and sum(ln.startswith("error:") for ln in lines) == 1
    assert message.format(**paths) in " ".join(res.output.split())
    assert not (tmp_path / "p.yaml").exists()  # refused before any output is written
    assert bars.read_bytes() == before


def test_real_setting_on_real_tuning_frames(shared_dir, tmp_path):
    """``AlgorithmBConfig.real()`` on every other frame of v07 (the tuning video; never v08)."""
    import xml.etree.ElementTree as ET

    if not (shared_dir / "data").is_dir():
        pytest.skip("../shared/data (the real m2cai16 frames) is missing")
    REAL = shared_dir / "data" / "m2cai16-tool-locations"

    keep = ("Grasper", "Bipolar", "Hook", "Scissors", "Clipper", "Irrigator")
    root = tmp_path / "v07"
    (root / "images" / "val").mkdir(parents=True)
    (root / "labels" / "val").mkdir(parents=True)
    for xml in sorted((REAL / "Annotations").glob("v07_*.xml"))[::2]:
        img = cv2.imread(str(REAL / "JPEGImages" / f"{xml.stem}.jpg"))
        h, w = img.shape[:2]
        rows = []
        for obj in ET.parse(xml).getroot().iter("object"):
            if obj.findtext("name") in keep:
                b = [float(obj.find("bndbox").findtext(k)) for k in ("xmin", "ymin", "xmax", "ymax")]
                x0, y0, x1, y1 = max(0, b[0]), max(0, b[1]), min(w, b[2]), min(h, b[3])
                rows.append(f"0 {(x0 + x1) / 2 / w} {(y0 + y1) / 2 / h} {(x1 - x0) / w} {(y1 - y0) / h}")
        (root / "images" / "val" / f"{xml.stem}.jpg").symlink_to(REAL / "JPEGImages" / f"{xml.stem}.jpg")
        (root / "labels" / "val" / f"{xml.stem}.txt").write_text("".join(r + "\n" for r in rows))
    (root / "data.yaml").write_text(yaml.safe_dump({"path": str(root), "val": "images/val", "names": ["instrument"]}))
    f = evaluate(collect_samples(root / "data.yaml", "val"), AlgorithmBConfig.real())
    assert f["positives"] > 80 and f["negatives"] > 60
    assert f["positive_keep"] >= REAL_MIN_KEEP and f["negative_reject"] >= REAL_MIN_REJECT


#: floors a few points under what real() gave on these frames (93 boxes: 88.2 % with a tip; 78
#: tissue boxes: 25.6 % rejected) and on the whole of v07 (90.2 %, 30.1 %; docstring of real())
REAL_MIN_KEEP = 0.85
REAL_MIN_REJECT = 0.2
