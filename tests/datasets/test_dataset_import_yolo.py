"""`dataset import --format yolo`: rows to the pixel, the source's split kept unless it leaks, rows checked."""

import json

from dataset_import_kit import assert_round_trip, make_yolo, one_line, read_back, run_import


def by_video(name: str) -> str:
    """A leak-free source split: whole videos."""
    return "val" if name.startswith("v03") else "train"


def by_frame(name: str) -> str:
    """A frame split, as a random split makes: v01 on both sides."""
    return "val" if name in ("v01_000002", "v03_000001") else "train"


def test_yolo_rows_round_trip_to_the_pixel_keeping_a_leak_free_source_split(tmp_path):
    src = make_yolo(tmp_path / "src", by_video)
    res = run_import(src, "yolo", tmp_path / "out")
    assert res.exit_code == 0, res.output
    assert_round_trip(tmp_path / "out")
    assert {n: s for n, (s, _) in read_back(tmp_path / "out").items()} == {n: by_video(n) for n in
                                                                         read_back(tmp_path / "out")}


def test_a_source_split_with_one_video_on_both_sides_is_refused_unless_re_split(tmp_path):
    src = make_yolo(tmp_path / "src", by_frame)
    res = run_import(src, "yolo", tmp_path / "out")
    assert res.exit_code == 2
    assert "group 'v01' is in train (1 frames) and val (1 frames) of the source" in one_line(res)
    assert "--train/--val" in one_line(res) and not (tmp_path / "out" / "data.yaml").exists()
    res = run_import(src, "yolo", tmp_path / "out", "--train", "v01,v02", "--val", "v03")
    assert res.exit_code == 0, res.output
    assert_round_trip(tmp_path / "out")
    assert read_back(tmp_path / "out")["v01_000002"][0] == "train"


def test_a_flat_yolo_source_needs_a_split_and_bad_rows_are_named(tmp_path):
    src = make_yolo(tmp_path / "src")
    res = run_import(src, "yolo", tmp_path / "out")
    assert res.exit_code == 2 and "no split given" in one_line(res)
    for k, (row, expected) in enumerate({"0 0.5 0.5 0.1 0.1 0.3 0.3": "7 values",
                                         "7 0.5 0.5 0.1 0.1": "class index 7 is beyond the 3 names",
                                         "0 0.5 nan 0.1 0.1": "non-finite coordinate",
                                         "0 0.5 x 0.1 0.1": "a coordinate is not a number"}.items()):
        (src / "labels" / "v02_000002.txt").write_text(row + "\n")
        res = run_import(src, "yolo", tmp_path / f"out{k}", "--train", "v01-v02", "--val", "v03")
        assert res.exit_code == 2, res.output
        assert expected in one_line(res) and "v02_000002.txt (row 1)" in one_line(res), one_line(res)


def test_a_missing_label_file_is_a_frame_without_box_counted(tmp_path):
    src = make_yolo(tmp_path / "src", by_video)
    (src / "labels" / "train" / "v02_000001.txt").unlink()
    res = run_import(src, "yolo", tmp_path / "out")
    assert res.exit_code == 0, res.output
    assert read_back(tmp_path / "out")["v02_000001"] == ("train", [])
    assert json.loads((tmp_path / "out" / "import.json").read_text())["notes"] == {"images_without_label_file": 1}
