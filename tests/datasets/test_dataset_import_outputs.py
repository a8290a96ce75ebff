"""`dataset import` outputs: never over or inside the source, source untouched, links or copies, a stop marked."""

import hashlib
import json
import os

from dataset_import_kit import assert_round_trip, make_voc, one_line, run_import

SPLIT = ["--train", "v01,v02", "--val", "v03"]


def digest(folder):
    """Names, sizes and contents of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_out_equal_to_or_inside_the_source_is_refused(tmp_path):
    src = make_voc(tmp_path / "src")
    before = digest(src)
    for out in (src, src / "yolo", src / "JPEGImages"):
        res = run_import(src, "voc", out, *SPLIT)
        assert res.exit_code == 2 and "--out" in one_line(res) and "input" in one_line(res), one_line(res)
    res = run_import(src, "voc", tmp_path, *SPLIT)  # SOURCE inside --out, beside images/: allowed
    assert res.exit_code == 0, res.output
    assert digest(src) == before
    nested = make_voc(tmp_path / "o2" / "images" / "src")  # but not where an import clears
    res = run_import(nested, "voc", tmp_path / "o2", *SPLIT)
    assert res.exit_code == 2 and "lies inside" in one_line(res) and "which an import clears" in one_line(res)


def test_images_are_hard_linked_or_copied_and_the_source_is_never_modified(tmp_path):
    src = make_voc(tmp_path / "src")
    before = digest(src)
    assert run_import(src, "voc", tmp_path / "linked", *SPLIT).exit_code == 0
    assert run_import(src, "voc", tmp_path / "copied", *SPLIT, "--copy").exit_code == 0
    img = src / "JPEGImages" / "v01_000001.jpg"
    assert os.path.samefile(img, tmp_path / "linked" / "images" / "train" / img.name)
    assert not os.path.samefile(img, tmp_path / "copied" / "images" / "train" / img.name)
    for out, how in (("linked", "linked"), ("copied", "copied")):
        assert json.loads((tmp_path / out / "import.json").read_text())["images"] == {how: 6}
        assert_round_trip(tmp_path / out)
    assert digest(src) == before


def test_a_second_import_replaces_the_first_and_a_foreign_data_set_is_refused(tmp_path):
    src = make_voc(tmp_path / "src")
    out = tmp_path / "out"
    assert run_import(src, "voc", out, *SPLIT).exit_code == 0
    (out / "labels" / "train.cache").write_text("stale")
    (out / "notes.txt").write_text("mine")
    assert run_import(src, "voc", out, "--train", "v01", "--val", "v02,v03").exit_code == 0
    assert not (out / "labels" / "train.cache").exists() and (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in (out / "images" / "train").iterdir()) == ["v01_000001.jpg", "v01_000002.jpg"]
    foreign = tmp_path / "foreign"
    (foreign / "images").mkdir(parents=True)
    res = run_import(src, "voc", foreign, *SPLIT)
    assert res.exit_code == 2 and "not written by `dataset import`" in one_line(res)


def test_an_interrupt_leaves_a_marked_partial_folder_without_data_yaml(tmp_path, monkeypatch):
    import scopepilot.datasets.importer as importer

    calls = []

    def stop_at_third(out, split, image, rows, link=True):
        calls.append(image)
        if len(calls) == 3:
            raise KeyboardInterrupt  # what Ctrl-C, or SIGTERM under sigterm_as_interrupt, raises
        return real(out, split, image, rows, link)

    real = importer.write_frame
    monkeypatch.setattr(importer, "write_frame", stop_at_third)
    src = make_voc(tmp_path / "src")
    out = tmp_path / "out"
    res = run_import(src, "voc", out, *SPLIT)
    assert res.exit_code == 130
    report = json.loads((out / "import.json").read_text())
    assert report["status"] == "interrupted" and report["frames_written"] == 2
    assert not (out / "data.yaml").exists() and "2 of 6 frames written" in one_line(res)
    assert not (out / ".scopepilot.lock").exists()
    monkeypatch.setattr(importer, "write_frame", real)
    assert run_import(src, "voc", out, *SPLIT).exit_code == 0  # the partial folder is the import's own: cleared
    assert json.loads((out / "import.json").read_text())["status"] == "ok"
    assert_round_trip(out)


def test_sigterm_is_an_interrupt(tmp_path, monkeypatch):
    import signal

    import scopepilot.datasets.importer as importer

    real = importer.write_frame

    def terminated(*args, **kw):
        os.kill(os.getpid(), signal.SIGTERM)  # handled by sigterm_as_interrupt in this (main) thread
        return real(*args, **kw)

    monkeypatch.setattr(importer, "write_frame", terminated)
    src = make_voc(tmp_path / "src")
    res = run_import(src, "voc", tmp_path / "out", *SPLIT)
    assert res.exit_code == 130
    assert json.loads((tmp_path / "out" / "import.json").read_text())["status"] == "interrupted"
    assert not (tmp_path / "out" / "data.yaml").exists()
