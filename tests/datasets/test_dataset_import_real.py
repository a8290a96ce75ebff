"""The real m2cai16-tool-locations frames (../shared/data): counts per video and class as its README states."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml
from dataset_import_kit import read_back, run_import

#: from ../shared/data/m2cai16-tool-locations/README.md
FRAMES = {"v01": 148, "v02": 266, "v03": 472, "v04": 192, "v05": 181, "v06": 438, "v07": 176, "v08": 448}
BOXES = {"Grasper": 1286, "Bipolar": 450, "SpecimenBag": 388, "Irrigator": 379, "Scissors": 321, "Clipper": 292,
         "Hook": 228}
SIZES = {"v01": (596, 334), "v02": (774, 434), "v03": (716, 402), "v04": (612, 344), "v05": (846, 476),
         "v06": (584, 328), "v07": (586, 328), "v08": (706, 396)}
KEPT = "Grasper,Bipolar,Hook,Scissors,Clipper,Irrigator"


@pytest.fixture(scope="module")
def m2cai(shared_dir, tmp_path_factory):
    src = shared_dir / "data" / "m2cai16-tool-locations"
    if not (src / "Annotations").is_dir():
        pytest.skip("../shared/data/m2cai16-tool-locations is not here")
    out = tmp_path_factory.mktemp("m2cai")
    res = run_import(src, "voc", out, "--train", "v01-v06", "--val", "v07", "--test", "v08",
                     classes=f"{KEPT},SpecimenBag=drop")
    assert res.exit_code == 0, res.output
    return src, out


def test_the_real_import_counts_match_the_readme(m2cai):
    _, out = m2cai
    report = json.loads((out / "import.json").read_text())
    assert {g: v["frames"] for g, v in report["groups"].items()} == FRAMES
    assert report["splits"]["train"]["groups"] == ["v01", "v02", "v03", "v04", "v05", "v06"]
    assert [report["splits"][s]["frames"] for s in ("train", "val", "test")] == [1697, 176, 448]
    kept = {c: sum(report["splits"][s]["boxes"][c] for s in report["splits"]) for c in KEPT.split(",")}
    assert kept == {c: n for c, n in BOXES.items() if c != "SpecimenBag"}
    assert report["dropped"]["boxes_by_class"] == {"SpecimenBag": 388}
    assert yaml.safe_load((out / "data.yaml").read_text())["names"] == dict(enumerate(KEPT.split(",")))


def test_the_real_labels_are_the_voc_boxes_in_each_videos_own_size(m2cai):
    src, out = m2cai
    got = read_back(out)  # de-normalised with each written image's own size
    for name in ("v01_002075", "v05_001275", "v08_000150", *sorted(got)[::97]):
        xml = ET.parse(src / "Annotations" / f"{name}.xml").getroot()
        w, h = SIZES[name[:3]]
        want = sorted((o.findtext("name"), *(min(max(float(o.findtext(f"bndbox/{k}")), 0), lim)
                                            for k, lim in (("xmin", w), ("ymin", h), ("xmax", w), ("ymax", h))))
                      for o in xml.findall("object") if o.findtext("name") != "SpecimenBag")
        have = sorted(got[name][1])
        assert [b[0] for b in have] == [b[0] for b in want], name
        assert np.allclose([b[1:] for b in have], [b[1:] for b in want], atol=0.5), name
