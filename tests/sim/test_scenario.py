"""Scenario files: the shipped Appendix F scenarios, unit conversion, and errors that name the field."""

import math
import textwrap

import numpy as np
import pytest
import yaml

from scenario_helpers import scenario_dict
from scopepilot.sim.scenario import (BUILTIN_SCENARIOS, ScenarioError, builtin_scenario, builtin_scenario_path,
                                     load_scenario, scenario_from_dict)


def test_six_scenarios_ship():
    assert BUILTIN_SCENARIOS == ("F2", "IV-A", "IV-B", "IV-C", "IV-D", "IV-E")
    for name in BUILTIN_SCENARIOS:
        assert builtin_scenario(name).name == name


def test_scenarios_reproduce_the_printed_seed_values():
    ivc = builtin_scenario("IV-C")
    assert ivc.rcm == pytest.approx((0.25, -0.25, -0.061))
    np.testing.assert_allclose(ivc.initial_flange_pose.matrix(),
                               [[0, -1, 0, 0.25], [-1, 0, 0, -0.25], [0, 0, -1, 0.05], [0, 0, 0, 1]])
    # F.6: P1 = (258 + 5 sin(πt), −239 + 5 cos(1.5πt), −216 + 0.5 sin(5πt)) mm
    t = np.array([0.0, 0.13, 0.77, 2.5])
    expected = np.stack([258 + 5 * np.sin(np.pi * t), -239 + 5 * np.cos(1.5 * np.pi * t),
                         -216 + 0.5 * np.sin(5 * np.pi * t)], axis=1) * 1e-3
    np.testing.assert_allclose(ivc.instruments[0].trajectory.positions(t), expected, atol=1e-15)
    assert [i.name for i in builtin_scenario("IV-E").instruments] == ["P1", "P3"]
    assert [i.name for i in builtin_scenario("IV-D").instruments] == ["P1", "P2", "P3"]
    assert builtin_scenario("IV-B").rcm[2] == pytest.approx(0.040)
    f2 = builtin_scenario("F2").instruments[0].trajectory
    np.testing.assert_allclose(f2.positions(np.array([0.0]))[0], [0.435, -0.245, -0.169])
    assert ivc.psi_ref == pytest.approx(-math.pi / 2) == pytest.approx(ivc.initial_roll())


def test_mm_files_are_converted_to_si(tmp_path):
    raw = yaml.safe_load(builtin_scenario_path("IV-A").read_text())
    assert raw["units"] == "mm" and raw["laparoscope"]["length"] == 200
    sc = builtin_scenario("IV-A")
    assert sc.laparoscope.length == pytest.approx(0.2)
    assert sc.controller.tracking.profile.v_max == pytest.approx(0.2)  # 200 mm/s
    assert sc.safety.insertion_max == pytest.approx(0.18)
    assert sc.controller.tracking.profile.r_px == 60  # pixels are not lengths


def test_waypoint_trajectory_in_mm(tmp_path):
    d = scenario_dict(units="mm", rcm=[250, -250, -61],
                      initial_flange_pose={"rotation": [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], "translation": [250, -250, 50]},
                      laparoscope={"length": 200}, tissue={"kind": "plane", "point": [0, 0, -250]},
                      controller={"kind": "space-vector"}, safety={"insertion_min": 20, "insertion_max": 180},
                      instruments=[{"name": "rec", "trajectory": {"kind": "waypoints",
                                                                  "points": [[0, 258, -239, -216], [1, 268, -239, -216]]}}])
    sc = scenario_from_dict(d)
    np.testing.assert_allclose(sc.instruments[0].trajectory.positions(np.array([0.5, 3.0])),
                               [[0.263, -0.239, -0.216], [0.268, -0.239, -0.216]])


def _error(**overrides) -> str:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(scenario_dict(**overrides), where="my.yaml")
    return str(info.value)


def test_errors_name_the_field():
    assert "rcm" in _error(rcm=[0.25, -0.25])
    msg = _error(controller={"kind": "space-vector", "tracking": {"profile": {"r_px": 300, "R_px": 200}}})
    assert "controller.tracking.profile" in msg and "R_px" in msg
    assert "laparoscope.length" in _error(laparoscope={"length": 0.1})  # lens above the RCM
    msg = _error(initial_flange_pose={"rotation": [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], "translation": [0.26, -0.25, 0.05]})
    assert "initial_flange_pose" in msg and "misses the RCM by 10.0 mm" in msg
    assert "initial_flange_pose.rotation" in _error(
        initial_flange_pose={"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 2]], "translation": [0.25, -0.25, 0.05]})
    assert "tissue" in _error(tissue={"kind": "plane", "point": [0, 0, -0.1]})  # lens under the tissue
    assert "instruments" in _error(instruments=[])
    assert "extra_field" in _error(extra_field=1)
    assert "my.yaml" in _error(dt=-1)
    assert "omega" in _error(instruments=[{"name": "a", "trajectory": {"kind": "sinusoids", "x": {"offset": 0.25,
                             "terms": [{"amplitude": 1, "omega": 1, "omega_pi": 1}]}, "y": {"offset": 0}, "z": {"offset": -0.2}}}])


def test_unknown_units_and_bad_yaml(tmp_path):
    assert "units" in _error(units="inch")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nrcm: [1, 2\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="IV-A"):
        builtin_scenario("IV-Z")


def test_user_file_round_trip(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(scenario_dict(name="mine")))
    assert load_scenario(path).name == "mine"


def test_the_detector_held_out_scene_is_far_from_every_training_scene():
    # the shipped detector is scored on HO-3 as "scenario settings not used in training"
    # (make eval-detector). The renderer places the lens, the trocars and the tissue patch
    # relative to the RCM, so that is the geometry that must differ: the tissue depth under
    # the RCM and each instrument's mean tip offset from it, against every training scene
    # (the model card's F2, IV-A, IV-B, IV-D, IV-E and benchmarks/scenarios/train/)
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "benchmarks" / "scenarios"
    training = [builtin_scenario(n) for n in ("F2", "IV-A", "IV-B", "IV-D", "IV-E")]
    training += [load_scenario(p) for p in sorted((root / "train").glob("*.yaml"))]
    assert [s.name for s in training[5:]] == ["TR-1", "TR-2", "TR-3"]
    t = np.linspace(0.0, 10.0, 201)

    def under_rcm(sc):
        tips = np.array([i.trajectory.positions(t).mean(axis=0) for i in sc.instruments]) - sc.rcm
        return sc.rcm[2] - sc.tissue.point[2], tips

    depth, tips = under_rcm(load_scenario(root / "HO-3.yaml"))
    for tr in training:
        d, p = under_rcm(tr)
        assert abs(d - depth) >= 0.03, (tr.name, d, depth)
        gap = np.linalg.norm(p[:, None] - tips[None], axis=-1).min()
        assert gap >= 0.03, (tr.name, gap)
    # HO-2, the earlier held-out scene, is not held out in this sense: IV-D is within 9 mm
    d, p = under_rcm(load_scenario(root / "HO-2.yaml"))
    d4, p4 = under_rcm(builtin_scenario("IV-D"))
    assert abs(d - d4) < 0.01 and np.linalg.norm(p[:, None] - p4[None], axis=-1).min() < 0.01
