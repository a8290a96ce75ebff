"""Rendered data sets: deterministic by seed, consistent YOLO labels, CLI errors name the field."""

import hashlib
import json

import numpy as np
from typer.testing import CliRunner

from render_testkit import ivd
from scopepilot.cli import app
from scopepilot.render.dataset import DatasetConfig, render_dataset


def _digest(folder):
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.suffix in (".jpg", ".txt", ".png"):
            h.update(p.relative_to(folder).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_same_seed_same_dataset_and_labels_match_meta(tmp_path):
    sc = ivd()
    cfg = DatasetConfig(frames=4, seed=11, randomize_every=2, preview_frames=4)
    a = render_dataset(sc, tmp_path / "a", cfg)
    render_dataset(sc, tmp_path / "b", cfg)
    render_dataset(sc, tmp_path / "c", cfg.model_copy(update={"seed": 12}))
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")
    assert a["frames"]["train"] + a["frames"]["val"] == 4
    # every detection row is a boxed tip of meta, normalized; pose rows carry the keypoint and visibility
    for meta_path in sorted((tmp_path / "a" / "meta").glob("*.json")):
        meta = json.loads(meta_path.read_text())
        split, name = meta["split"], meta_path.stem
        det = [list(map(float, r.split())) for r in (tmp_path / "a" / "labels" / split / f"{name}.txt").read_text().splitlines()]
        pose = [list(map(float, r.split())) for r in (tmp_path / "a" / "keypoints" / split / f"{name}.txt").read_text().splitlines()]
        boxed = [t for t in meta["tips"] if t["box_px"] is not None]
        assert len(det) == len(pose) == len(boxed)
        for d, p, t in zip(det, pose, boxed):
            assert np.allclose(d[1:5], np.array(t["box_px"]) / [640, 480, 640, 480], atol=1e-5)
            assert p[:5] == d and int(p[7]) == t["visibility"]
            if t["visibility"] > 0:
                assert np.allclose(p[5:7], np.array(t["uv_px"]) / [640, 480], atol=1e-5)
    assert (tmp_path / "a" / "preview.png").stat().st_size > 10_000
    assert "names:" in (tmp_path / "a" / "data.yaml").read_text()


def test_cli_rejects_an_unknown_scenario(tmp_path):
    res = CliRunner().invoke(app, ["dataset", "render", "--scenario", "IV-Z", "--frames", "1", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "unknown built-in scenario 'IV-Z'" in " ".join(res.output.split())


def test_eval_refuses_a_folder_that_is_not_a_rendered_dataset(tmp_path):
    res = CliRunner().invoke(app, ["dataset", "eval", "--data", str(tmp_path)])
    assert res.exit_code == 2
    assert "no meta/*.json" in " ".join(res.output.split())  # rich wraps long lines
