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


def test_geometry_randomization_stays_in_its_bounds_and_is_off_by_default():
    import math

    import mujoco

    from scopepilot.render.dataset import VARY_GEOMETRY, sample_geometry
    from scopepilot.render.scene import EndoscopeScene

    sc = ivd()
    scene = EndoscopeScene(sc)
    trocars = scene.base_p_trocars
    rcm = np.asarray(sc.rcm)
    # off: nothing moves and nothing is drawn, so a data set without it is the one it always was
    rng = np.random.default_rng(1)
    before = rng.bit_generator.state
    shift, same = sample_geometry(sc, DatasetConfig(), trocars, rng)
    assert not shift.any() and same is trocars and rng.bit_generator.state == before
    cfg = DatasetConfig(**VARY_GEOMETRY)
    lateral, spins, scales = [], [], []
    for k in range(400):
        shift, moved = sample_geometry(sc, cfg, trocars, np.random.default_rng(k))
        lateral.append(math.hypot(shift[0], shift[1]))
        assert abs(shift[2]) <= 0.03
        assert np.allclose(moved[:, 2], trocars[:, 2])  # still on the abdominal wall
        a0 = np.arctan2(*(trocars - rcm)[:, 1::-1].T)
        a1 = np.arctan2(*(moved - rcm)[:, 1::-1].T)
        turn = np.angle(np.exp(1j * (a1 - a0)))
        assert np.allclose(turn, turn[0])  # the fan turns as a whole
        spins.append(abs(turn[0]))
        scales += list(np.linalg.norm((moved - rcm)[:, :2], axis=1) / np.linalg.norm((trocars - rcm)[:, :2], axis=1))
    assert max(lateral) <= 0.04 and max(lateral) > 0.038  # the whole disc is used
    assert max(spins) <= math.radians(60) + 1e-12 and max(spins) > math.radians(55)
    assert 0.7 - 1e-12 <= min(scales) < 0.72 and 1.28 < max(scales) <= 1.3 + 1e-12
    # the scene puts each shaft on the line from its tip to the trocar it is given
    tips = np.array([i.trajectory.positions(np.zeros(1))[0] for i in sc.instruments])
    scene.pose(np.eye(4), tips, 0.0, base_p_trocars=moved)
    for ins, mid in zip(scene.instruments, scene._inst_mocap):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, scene.data.mocap_quat[mid])
        axis = moved[ins.index] - tips[ins.index]
        assert np.allclose(R.reshape(3, 3)[:, 2], axis / np.linalg.norm(axis), atol=1e-9)


def test_vary_geometry_renders_its_own_deterministic_data_set(tmp_path):
    runner = CliRunner()
    args = ["dataset", "render", "--scenario", "IV-D", "--frames", "3", "--seed", "5"]
    for name, extra in (("a", ["--vary-geometry"]), ("b", ["--vary-geometry"]), ("c", [])):
        res = runner.invoke(app, args + extra + ["--out", str(tmp_path / name)])
        assert res.exit_code == 0, res.output
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")
    meta = json.loads((tmp_path / "a" / "dataset.json").read_text())["config"]
    assert meta["tip_shift"] == [0.04, 0.03] and meta["trocar_spin_deg"] == 60.0


def test_cli_mixes_built_in_scenarios_and_scenario_files(tmp_path):
    # --scenario-file used to take one file and silently drop every --scenario beside it
    from pathlib import Path

    tr1 = Path(__file__).resolve().parents[2] / "benchmarks" / "scenarios" / "train" / "TR-1.yaml"
    res = CliRunner().invoke(app, ["dataset", "render", "--scenario", "IV-D", "-f", str(tr1), "--frames", "2",
                                   "--val-fraction", "0", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in (tmp_path / "images" / "train").iterdir())
    assert names == ["IV-D_00000.jpg", "IV-D_00001.jpg", "TR-1_00000.jpg", "TR-1_00001.jpg"]
    # the file is the second scenario: seed + 1, as a second --scenario would be
    assert json.loads((tmp_path / "dataset-TR-1.json").read_text())["config"]["seed"] == 1
    again = CliRunner().invoke(app, ["dataset", "render", "-f", str(tr1), "-f", str(tr1), "--frames", "1",
                                     "--out", str(tmp_path / "twice")])
    assert again.exit_code == 2
    assert "scenario name 'TR-1' is given twice" in " ".join(again.output.split())


def test_classes_option_sets_every_label_and_names_the_field_when_wrong(tmp_path):
    # --classes scissors exists to add examples of the weak class: every box must carry it
    runner = CliRunner()
    res = runner.invoke(app, ["dataset", "render", "--scenario", "IV-D", "--frames", "3", "--val-fraction", "0",
                              "--classes", "scissors", "--out", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    ids = [line.split()[0] for f in (tmp_path / "s" / "labels" / "train").glob("*.txt")
           for line in f.read_text().splitlines()]
    assert len(ids) >= 3 and set(ids) == {"1"}
    scene = json.loads((tmp_path / "s" / "dataset.json").read_text())["config"]["scene"]
    assert scene["classes"] == ["scissors"] * 3
    for given, message in (("scissors,grasper", "scenario 'IV-D' has 3 instruments, got 2 classes"),
                           ("knife", "--classes: unknown class 'knife'")):
        bad = runner.invoke(app, ["dataset", "render", "--scenario", "IV-D", "--frames", "1", "--classes", given,
                                  "--out", str(tmp_path / "bad")])
        assert bad.exit_code == 2
        assert message in " ".join(bad.output.split())
