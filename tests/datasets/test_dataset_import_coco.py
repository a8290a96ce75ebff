"""`dataset import --format coco`: [x, y, w, h] boxes to the pixel, sizes checked, malformed JSON named."""

import json

from dataset_import_kit import BOXES, assert_round_trip, make_coco, one_line, read_back, run_import

SPLIT = ["--train", "v01-v02", "--val", "v03"]


def test_coco_boxes_round_trip_to_the_pixel(tmp_path):
    src = make_coco(tmp_path / "src")
    res = run_import(src, "coco", tmp_path / "out", *SPLIT)
    assert res.exit_code == 0, res.output
    assert_round_trip(tmp_path / "out")
    assert read_back(tmp_path / "out")["v02_000002"] == ("train", [])  # listed without annotations: no box


def test_a_coco_file_given_as_source_and_crowd_boxes_skipped_and_counted(tmp_path):
    src = make_coco(tmp_path / "src")
    ann = src / "annotations" / "instances.json"
    data = json.loads(ann.read_text())
    data["annotations"][0]["iscrowd"] = 1
    ann.write_text(json.dumps(data))
    res = run_import(ann, "coco", tmp_path / "out", *SPLIT)  # images found under SOURCE's folder/images
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "out" / "import.json").read_text())
    assert report["notes"] == {"crowd_boxes_skipped": 1}
    assert sum(len(b) for _, b in read_back(tmp_path / "out").values()) == 5  # 8 boxes, 2 bags, 1 crowd


def test_a_coco_size_mismatch_is_refused_naming_the_image(tmp_path):
    src = make_coco(tmp_path / "src")
    ann = src / "annotations" / "instances.json"
    data = json.loads(ann.read_text())
    data["images"][2]["height"] = 81
    ann.write_text(json.dumps(data))
    res = run_import(src, "coco", tmp_path / "out", *SPLIT)
    assert res.exit_code == 2
    assert "v02_000001.jpg: the image is 120×80 px but" in one_line(res) and "120×81 px" in one_line(res)


def test_malformed_coco_files_are_one_line_errors_naming_the_file(tmp_path):
    cases = {
        '{"images": [': "is not valid JSON (line 1",
        '[1, 2]': "the top level is a list",
        '{"images": [], "categories": []}': "'annotations' is missing",
        json.dumps({"images": [{"id": 1, "file_name": "v01_000001.jpg", "width": 96, "height": 64}],
                    "annotations": [{"image_id": 1, "category_id": 1, "bbox": [1, 2, "3", 4]}],
                    "categories": [{"id": 1, "name": "Grasper"}]}): "is not four numbers",
        json.dumps({"images": [], "annotations": [{"image_id": 7, "category_id": 1, "bbox": [1, 2, 3, 4]}],
                    "categories": [{"id": 1, "name": "Grasper"}]}): "image_id 7 is not in 'images'",
        '{"images": [], "annotations": [{"image_id": 1, "bbox": [NaN, 0, 1, 1]}], "categories": []}':
            "image_id 1 is not in 'images'",
    }
    for k, (text, expected) in enumerate(cases.items()):
        src = make_coco(tmp_path / f"src{k}")
        (src / "annotations" / "instances.json").write_text(text)
        res = run_import(src, "coco", tmp_path / f"out{k}", *SPLIT)
        assert res.exit_code == 2, (text, res.output)
        assert expected in one_line(res) and "instances.json" in one_line(res), one_line(res)
        assert "Traceback" not in res.output


def test_a_nan_coco_box_is_refused(tmp_path):
    src = make_coco(tmp_path / "src")
    ann = src / "annotations" / "instances.json"
    ann.write_text(ann.read_text().replace('"bbox": [10, 12,', '"bbox": [NaN, 12,', 1))
    res = run_import(src, "coco", tmp_path / "out", *SPLIT)
    assert res.exit_code == 2 and "non-finite coordinate" in one_line(res) and "annotations[0]" in one_line(res)
