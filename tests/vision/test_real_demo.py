"""``scopepilot real-demo`` on a tiny generated frame folder in m2cai16's layout, scored with the synthetic model.

The folder holds ``JPEGImages/vNN_FFFFFF.jpg`` of two videos and VOC ``Annotations/`` (a
SpecimenBag box, a box past the image edge, a frame without an XML); the figures of the page
are recounted here from the CSV and the XML files, read independently of scopepilot.
"""

import csv
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from track_csv_rows import track_csv_frames
from scopepilot.cli import app
from scopepilot.vision.tip_metrics import FrameTips, tip_metrics
from scopepilot.vision.synthetic import render_frame

runner = CliRunner()
W, H = 586, 328  # v07's size: not the synthetic model's 320x256 input, not 4:3
VIDEO = "v03"
FRAME_NUMBERS = [25, 200, 375, 550, 725]  # 7 s apart at 25 frames/s, as in the data set
UNLABELLED = 550  # no XML: left out of the figures
BAG = 200  # its first box is a SpecimenBag: no instrument


def _xml(name: str, objects: list[tuple[str, float, float, float, float]]) -> str:
    objs = "".join(f"<object><name>{c}</name><bndbox><xmin>{x0:.1f}</xmin><ymin>{y0:.1f}</ymin><xmax>{x1:.1f}</xmax>"
                   f"<ymax>{y1:.1f}</ymax></bndbox></object>" for c, x0, y0, x1, y1 in objects)
    return (f"<annotation><filename>{name}</filename><size><width>{W}</width><height>{H}</height><depth>3</depth>"
            f"</size>{objs}</annotation>")


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    """``JPEGImages/`` and ``Annotations/`` of video v03 (5 frames) and v04 (2 frames, never selected)."""
    root = tmp_path_factory.mktemp("m2cai")
    (root / "JPEGImages").mkdir()
    (root / "Annotations").mkdir()
    for video, numbers in ((VIDEO, FRAME_NUMBERS), ("v04", [25, 200])):
        for k, f in enumerate(numbers):
            fr = render_frame(9_100_000 + 10 * int(video[1:]) + k, width=W, height=H, n_instruments=2)
            name = f"{video}_{f:06d}.jpg"
            cv2.imwrite(str(root / "JPEGImages" / name), fr.image, [cv2.IMWRITE_JPEG_QUALITY, 95])
            if video == VIDEO and f == UNLABELLED:
                continue
            objects = []
            for j, t in enumerate(fr.instruments):
                u, v, w, h = t.box
                cls = "SpecimenBag" if (f == BAG and j == 0) else ("Grasper", "Scissors")[t.class_id]
                objects.append((cls, u - w / 2, v - h / 2, u + w / 2, v + h / 2))
            if f == FRAME_NUMBERS[-1]:
                objects.append(("Hook", -3.0, 300.0, 40.0, H + 9.0))  # dragged past the edge, as in m2cai16
            (root / "Annotations" / f"{name[:-4]}.xml").write_text(_xml(name, objects))
    return root


def _text(res) -> str:
    return " ".join(res.output.split())  # stdout and stderr, unwrapped


def _run(data: Path, out: Path, *args: str):
    return runner.invoke(app, ["real-demo", "--frames", str(data), "--video", VIDEO, "--out", str(out),
                               "--model", "synthetic", *args])


@pytest.fixture(scope="module")
def demo(data, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demo") / "real-demo"
    res = _run(data, out, "--labels", str(data / "Annotations"), "--stills", "3")
    assert res.exit_code == 0, res.output
    return out


def _video_frames(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    ok, img = cap.read()
    while ok:
        frames.append(img)
        ok, img = cap.read()
    cap.release()
    return frames


def _xml_boxes(xml: Path) -> np.ndarray:
    """The instrument boxes of one XML, clipped to the frame, SpecimenBag left out."""
    boxes = []
    for obj in ET.parse(xml).getroot().iter("object"):
        if obj.findtext("name") == "SpecimenBag":
            continue
        b = obj.find("bndbox")
        x0, y0, x1, y1 = (float(b.findtext(k)) for k in ("xmin", "ymin", "xmax", "ymax"))
        boxes.append((min(max(x0, 0), W), min(max(y0, 0), H), min(max(x1, 0), W), min(max(y1, 0), H)))
    return np.array(boxes, float).reshape(-1, 4)


def test_the_clip_and_the_annotated_video_hold_every_selected_frame_at_its_size(demo):
    for name in ("frames.mp4", "annotated.mp4"):
        frames = _video_frames(demo / name)
        assert len(frames) == len(FRAME_NUMBERS), name  # v04's frames are not selected
        assert {f.shape[:2] for f in frames} == {(H, W)}, name


def test_the_csv_has_every_frame_and_frames_csv_names_its_image(demo):
    assert sorted(track_csv_frames(demo / "tips.csv")) == list(range(len(FRAME_NUMBERS)))
    rows = list(csv.DictReader((demo / "frames.csv").open()))
    assert [r["file"] for r in rows] == [f"{VIDEO}_{f:06d}.jpg" for f in FRAME_NUMBERS]
    assert float(rows[1]["recording_time_s"]) == pytest.approx(200 / 25)


def test_the_page_names_the_frames_licence_and_shows_the_stills(demo):
    page = (demo / "index.html").read_text()
    licence = re.search(r'<p id="licence">(.*?)</p>', page, re.S).group(1)
    assert "CC BY-NC-SA 4.0" in licence and "non-commercial" in licence
    stills = re.findall(r'<img src="([^"]+)"', page)
    assert stills[0] == "still.png" and len(stills) == 3
    assert all((demo / s).is_file() for s in stills)
    assert cv2.imread(str(demo / "still.png")).shape[:2] == (H, W)
    assert 'src="annotated.mp4"' in page


def test_the_mosaic_tiles_the_stills_with_the_labelled_boxes_in_yellow(demo, data):
    from scopepilot.cli.real_demo import GROUND_TRUTH_BGR, MOSAIC

    mosaic = cv2.imread(str(demo / MOSAIC))
    assert mosaic is not None and 'href="mosaic.png"' in (demo / "index.html").read_text()
    tile_h = round(H * 480 / W)
    assert mosaic.shape[:2] == (tile_h, 3 * 480)  # three stills in one row, each 480 px wide
    still = cv2.resize(cv2.imread(str(demo / "still.png")), (480, tile_h), interpolation=cv2.INTER_AREA)
    green = np.all(np.abs(mosaic[:, :480].astype(int) - GROUND_TRUTH_BGR) < 30, axis=2)
    was_green = np.all(np.abs(still.astype(int) - GROUND_TRUTH_BGR) < 30, axis=2)
    assert green.sum() > was_green.sum() + 100  # the boxes' outlines were drawn over the still


def test_the_figures_of_the_page_are_the_tip_metrics_of_the_csv(demo, data):
    rows = track_csv_frames(demo / "tips.csv")
    frames = []
    for i, f in enumerate(FRAME_NUMBERS):
        xml = data / "Annotations" / f"{VIDEO}_{f:06d}.xml"
        if not xml.exists():
            continue  # an unlabelled frame is not counted
        tips, fused = rows[i]
        frames.append(FrameTips(np.array(tips, float).reshape(-1, 2), None if fused is None else np.array(fused),
                                _xml_boxes(xml), (W / 2, H / 2)))
    expected = tip_metrics(frames)
    assert expected.frames == len(FRAME_NUMBERS) - 1 and expected.tips > 0
    page = (demo / "index.html").read_text()
    shown = dict(re.findall(r'<td id="(\w+)" data-value="([^"]+)"', page))
    assert set(shown) == {"instrument_recall", "tip_precision", "false_tips_per_frame", "fused_nearer_share",
                          "frames_with_instruments_no_tip_share", "frames_with_instruments_no_tip_on_instrument_share"}
    for key, value in shown.items():
        want = getattr(expected, key)
        assert (np.isnan(want) and value == "nan") or float(value) == want, key


def test_yolo_labels_are_read_as_the_import_writes_them(data, tmp_path):
    """A YOLO label folder (normalised rows, the set's data.yaml naming the classes) gives the same boxes."""
    labels = tmp_path / "set" / "labels" / "val"
    labels.mkdir(parents=True)
    (tmp_path / "set" / "data.yaml").write_text("names:\n  0: Grasper\n  1: Scissors\n  2: Hook\n  3: SpecimenBag\n")
    ids = {"Grasper": 0, "Scissors": 1, "Hook": 2, "SpecimenBag": 3}
    for xml in (data / "Annotations").glob(f"{VIDEO}_*.xml"):
        rows = []
        for obj in ET.parse(xml).getroot().iter("object"):
            b = obj.find("bndbox")
            x0, y0, x1, y1 = (min(max(float(b.findtext(k)), 0), lim) for k, lim in
                              (("xmin", W), ("ymin", H), ("xmax", W), ("ymax", H)))
            rows.append(f"{ids[obj.findtext('name')]} {(x0 + x1) / 2 / W:.6f} {(y0 + y1) / 2 / H:.6f} "
                        f"{(x1 - x0) / W:.6f} {(y1 - y0) / H:.6f}")
        (labels / f"{xml.stem}.txt").write_text("\n".join(rows) + "\n")
    res = _run(data, tmp_path / "out", "--labels", str(labels), "--stills", "1")
    assert res.exit_code == 0, res.output
    page = (tmp_path / "out" / "index.html").read_text()
    assert f"{len(FRAME_NUMBERS) - 1} of {len(FRAME_NUMBERS)} frames labelled" in page
    boxes = int(re.search(r'id="instrument_recall"[^>]*>[^<]*</td><td>\d+/(\d+)</td>', page).group(1))
    assert boxes == sum(len(_xml_boxes(x)) for x in (data / "Annotations").glob(f"{VIDEO}_*.xml"))


def test_a_rerun_removes_the_stills_of_the_earlier_run_and_keeps_other_files(data, tmp_path):
    out = tmp_path / "out"
    assert _run(data, out, "--stills", "3", "--max-frames", "4").exit_code == 0
    (out / "notes.txt").write_text("mine")
    res = _run(data, out, "--stills", "1", "--max-frames", "2")
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.glob("still*.png")) == ["still.png"]
    assert (out / "notes.txt").read_text() == "mine"
    assert len(_video_frames(out / "frames.mp4")) == 2
    assert "No labels given" in (out / "index.html").read_text()


@pytest.mark.parametrize("args, needle", [
    (["--video", "v09"], "no frame v09_FFFFFF.jpg"),
    (["--video", "seven"], "--video: 'seven' is not a video id"),
    (["--fps", "0"], "--fps: must be greater than 0"),
    (["--model", "real-ish.onnx"], "not found"),
])
def test_bad_options_are_one_line_errors_before_any_work(data, tmp_path, args, needle):
    out = tmp_path / "out"
    res = runner.invoke(app, ["real-demo", "--frames", str(data), "--video", VIDEO, "--out", str(out),
                              "--model", "synthetic", *args])
    assert res.exit_code == 2 and needle in _text(res), res.output
    assert not out.exists()
    if args[0] == "--video" and args[1] == "v09":
        assert "v03, v04" in _text(res)  # the videos the folder holds


def test_labels_without_this_video_are_refused(data, tmp_path):
    empty = tmp_path / "labels"
    empty.mkdir()
    (empty / "v04_000025.txt").write_text("")
    res = _run(data, tmp_path / "out", "--labels", str(empty))
    assert res.exit_code == 2 and "holds no label file of v03" in _text(res), res.output


def test_an_output_inside_the_frames_folder_is_refused(data):
    res = _run(data, data / "JPEGImages" / "demo")
    assert res.exit_code == 2 and "lies inside the input" in _text(res), res.output


def test_a_frame_that_is_no_image_is_one_line_naming_it_and_leaves_no_clip(data, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(data / "JPEGImages", broken)
    jpg = broken / f"{VIDEO}_{FRAME_NUMBERS[2]:06d}.jpg"
    jpg.write_bytes(jpg.read_bytes()[:40])  # cut inside the header
    res = runner.invoke(app, ["real-demo", "--frames", str(broken), "--video", VIDEO, "--out", str(tmp_path / "out"),
                              "--model", "synthetic"])
    assert res.exit_code == 2 and f"--frames: {jpg}" in _text(res), res.output
    assert not (tmp_path / "out" / "frames.mp4").exists() and not list((tmp_path / "out").glob(".*partial*"))
