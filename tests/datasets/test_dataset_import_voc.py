"""`dataset import --format voc`: boxes to the pixel, classes dropped and refused, sizes checked, files named."""

import json

import yaml
from dataset_import_kit import BOXES, SIZES, assert_round_trip, make_voc, one_line, read_back, run_import, voc_xml

SPLIT = ["--train", "v01,v02", "--val", "v03"]


def test_voc_boxes_round_trip_to_the_pixel_and_data_yaml_names_match(tmp_path):
    src = make_voc(tmp_path / "src")
    res = run_import(src, "voc", tmp_path / "out", *SPLIT)
    assert res.exit_code == 0, res.output
    assert_round_trip(tmp_path / "out")
    data = yaml.safe_load((tmp_path / "out" / "data.yaml").read_text())
    assert data["names"] == {0: "Grasper", 1: "Hook"}
    assert data["path"] == str((tmp_path / "out").resolve())
    assert (data["train"], data["val"]) == ("images/train", "images/val") and "test" not in data
    splits = {name: split for name, (split, _) in read_back(tmp_path / "out").items()}
    assert splits == {n: "val" if n.startswith("v03") else "train" for n in BOXES}


def test_a_dropped_class_disappears_its_frame_stays_and_the_drop_is_counted(tmp_path):
    src = make_voc(tmp_path / "src")
    assert run_import(src, "voc", tmp_path / "out", *SPLIT).exit_code == 0
    got = read_back(tmp_path / "out")
    assert all(b[0] != "SpecimenBag" for _, boxes in got.values() for b in boxes)
    assert "v02_000002" in got and got["v02_000002"][1] == []  # a frame of no box is kept
    report = json.loads((tmp_path / "out" / "import.json").read_text())
    assert report["status"] == "ok"
    assert report["classes"] == {"Grasper": "Grasper", "Hook": "Hook", "SpecimenBag": None}
    assert report["dropped"]["boxes_by_class"] == {"SpecimenBag": 2}
    assert report["splits"]["train"]["dropped_boxes"] == {"SpecimenBag": 1}
    assert report["splits"]["train"]["boxes"] == {"Grasper": 2, "Hook": 2}
    assert report["splits"]["val"]["frames"] == 2 and report["splits"]["val"]["groups"] == ["v03"]


def test_rename_merges_classes_in_output_order(tmp_path):
    src = make_voc(tmp_path / "src")
    res = run_import(src, "voc", tmp_path / "out", *SPLIT, classes="Hook=Tool,Grasper=Tool,SpecimenBag=Bag")
    assert res.exit_code == 0, res.output
    assert yaml.safe_load((tmp_path / "out" / "data.yaml").read_text())["names"] == {0: "Tool", 1: "Bag"}
    renamed = {n: [("Bag" if b[0] == "SpecimenBag" else "Tool", *b[1:]) for b in bxs] for n, bxs in BOXES.items()}
    assert_round_trip(tmp_path / "out", renamed, dropped=())


def test_a_class_not_named_is_refused_naming_it_and_listing_the_classes(tmp_path):
    src = make_voc(tmp_path / "src")
    res = run_import(src, "voc", tmp_path / "out", *SPLIT, classes="Grasper,Hook")
    assert res.exit_code == 2
    msg = one_line(res)
    assert "does not name 'SpecimenBag'" in msg and "Grasper (3)" in msg and "Hook (3)" in msg
    assert "Traceback" not in res.output and not (tmp_path / "out" / "data.yaml").exists()


def test_a_size_that_differs_from_the_image_is_refused_naming_the_file(tmp_path):
    src = make_voc(tmp_path / "src")
    w, h = SIZES["v02"]
    (src / "Annotations" / "v02_000001.xml").write_text(voc_xml("v02_000001", w + 2, h, BOXES["v02_000001"]))
    res = run_import(src, "voc", tmp_path / "out", *SPLIT)
    assert res.exit_code == 2
    msg = one_line(res)
    assert "v02_000001.jpg" in msg and f"{w}×{h} px" in msg and f"{w + 2}×{h} px" in msg


def test_boxes_beyond_the_image_are_clipped_and_zero_area_ones_dropped_counted(tmp_path):
    boxes = {"v01_000001": [("Grasper", -3, 2, 40, 70), ("Hook", 20, 10, 20, 30), ("Hook", 100, 5, 120, 9)],
             "v03_000001": [("Hook", 1, 1, 5, 5)]}
    src = make_voc(tmp_path / "src", boxes)
    res = run_import(src, "voc", tmp_path / "out", "--train", "v01", "--val", "v03", classes="Grasper,Hook")
    assert res.exit_code == 0, res.output
    w, h = SIZES["v01"]
    assert_round_trip(tmp_path / "out", {"v01_000001": [("Grasper", 0, 2, 40, h)], "v03_000001": boxes["v03_000001"]})
    report = json.loads((tmp_path / "out" / "import.json").read_text())
    assert report["clipped_boxes"] == 1 and report["dropped"]["degenerate_boxes"] == 2
    assert "clipped to the image: 1" in one_line(res) and "2 of zero area" in one_line(res)


def test_malformed_and_corrupt_annotations_are_one_line_errors_naming_the_file(tmp_path):
    cases = {
        "<annotation><size>": "is not valid XML",
        voc_xml("v01_000001", 96, 64, [("Grasper", "nan", 1, 5, 5)]): "non-finite coordinate",
        voc_xml("v01_000001", 96, 64, [("Grasper", 30, 1, 5, 5)]): "corners swapped",
        voc_xml("v01_000001", 96, 64, [("Grasper", "a", 1, 5, 5)]): "xmin is not a number",
        voc_xml("v01_000001", 96, 64, []).replace("<width>96</width>", ""): "<size>: width is missing",
    }
    for k, (text, expected) in enumerate(cases.items()):
        src = make_voc(tmp_path / f"src{k}")
        (src / "Annotations" / "v01_000001.xml").write_text(text)
        res = run_import(src, "voc", tmp_path / f"out{k}", *SPLIT)
        assert res.exit_code == 2, (text, res.output)
        assert expected in one_line(res) and "v01_000001.xml" in one_line(res), one_line(res)
        assert "Traceback" not in res.output
