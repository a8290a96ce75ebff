"""The split by group (video): a leak refused, groups in no split listed, ranges, --group, --rest."""

import json

import pytest
from dataset_import_kit import make_voc, one_line, read_back, run_import

from scopepilot.datasets.records import DatasetError
from scopepilot.datasets.split import expand


def test_one_video_in_two_splits_is_refused(tmp_path):
    src = make_voc(tmp_path / "src")
    res = run_import(src, "voc", tmp_path / "out", "--train", "v01-v02", "--val", "v02,v03")
    assert res.exit_code == 2
    assert "group 'v02' is in both --train and --val: one video on both sides" in one_line(res)
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_groups_in_no_split_are_listed_unless_rest_says_where(tmp_path):
    src = make_voc(tmp_path / "src")
    res = run_import(src, "voc", tmp_path / "out", "--train", "v01", "--val", "v03")
    assert res.exit_code == 2 and "groups v02 are in no split" in one_line(res) and "--rest drop" in one_line(res)
    res = run_import(src, "voc", tmp_path / "out", "--train", "v01", "--val", "v03", "--rest", "drop")
    assert res.exit_code == 0, res.output
    assert not any(n.startswith("v02") for n in read_back(tmp_path / "out"))
    report = json.loads((tmp_path / "out" / "import.json").read_text())
    assert report["dropped"]["groups"] == {"v02": 2} and report["groups"]["v02"]["split"] is None
    res = run_import(src, "voc", tmp_path / "out2", "--val", "v03", "--test", "v02", "--rest", "train")
    assert res.exit_code == 0, res.output
    assert {n[:3]: s for n, (s, _) in read_back(tmp_path / "out2").items()} == {"v01": "train", "v02": "test",
                                                                               "v03": "val"}


def test_a_group_named_but_absent_and_an_empty_val_are_refused(tmp_path):
    src = make_voc(tmp_path / "src")
    res = run_import(src, "voc", tmp_path / "out", "--train", "v01,v02", "--val", "v7", "--test", "v03")
    assert res.exit_code == 2 and "--val: no frame is in group 'v7'" in one_line(res) and "v03 (2)" in one_line(res)
    res = run_import(src, "voc", tmp_path / "out", "--train", "v01-v03")
    assert res.exit_code == 2 and "the val split is empty" in one_line(res)


def test_a_group_regex_of_its_own(tmp_path):
    src = make_voc(tmp_path / "src")
    res = run_import(src, "voc", tmp_path / "out", "--group", r"_(\d)\d+\.jpg$", "--train", "0", "--val", "0")
    assert res.exit_code == 2 and "in both --train and --val" in one_line(res)  # frames grouped by digit
    res = run_import(src, "voc", tmp_path / "out", "--group", r"^v0(\d)", "--train", "1-2", "--val", "3")
    assert res.exit_code == 0, res.output
    for bad, msg in ((r"^v(\d)(\d)", "2 capture groups"), (r"^(x", "not a valid regular expression"),
                     (r"^(w\d+)", "finds no group in the file name v01_000001.jpg")):
        res = run_import(src, "voc", tmp_path / "out", "--group", bad, "--train", "v01", "--val", "v03")
        assert res.exit_code == 2 and msg in one_line(res), one_line(res)


def test_ranges_keep_their_padding_and_a_known_name_is_never_a_range():
    assert expand("v01-v03,v09", set(), "--train") == ["v01", "v02", "v03", "v09"]
    assert expand("v8-v10", set(), "--train") == ["v8", "v9", "v10"]
    assert expand("case-1,2021-2022", {"2021-2022"}, "--train") == ["case-1", "2021-2022"]
    with pytest.raises(DatasetError, match="runs backwards"):
        expand("v06-v01", set(), "--train")
