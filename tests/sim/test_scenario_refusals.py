"""Scenario files that used to run silently wrong: every one is refused, naming the field (issue 20)."""

import math

import numpy as np
import pytest
import yaml

from scenario_helpers import IVC_SI, scenario_dict, static_instrument
from scopepilot.config import unitless_float_fields
from scopepilot.control.registry import CONTROLLERS
from scopepilot.sim.scenario import Scenario, ScenarioError, builtin_scenario, load_scenario, scenario_from_dict


def _error(d: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(d, where="my.yaml")
    return str(info.value)


def _with(path: str, value) -> dict:
    """IV-C (SI) with the value at a dotted path replaced (list indices as numbers)."""
    d = scenario_dict()
    node = d
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return d


# ------------------------------------------------------------------ tissue protection
def test_a_plane_whose_normal_points_out_of_the_cavity_is_refused():
    msg = _error(scenario_dict(tissue={"kind": "plane", "point": [0, 0, -0.25], "normal": [0, 0, -1]}))
    assert "tissue" in msg and "trocar" in msg and "flip its sign" in msg


def test_a_sphere_around_the_trocar_is_refused():
    msg = _error(scenario_dict(tissue={"kind": "sphere", "centre": [0.25, -0.25, -0.1], "radius": 0.1}))
    assert "tissue" in msg and "inside the tissue" in msg


@pytest.mark.parametrize("path", ["tissue.point.2", "tissue.normal.0", "rcm.1", "roll_reference_deg",
                                  "instruments.0.trajectory.x.offset",
                                  "instruments.0.trajectory.x.terms.0.amplitude",
                                  "instruments.0.trajectory.x.terms.0.omega",
                                  "instruments.0.trajectory.x.terms.0.phase",
                                  "safety.rcm_alarm", "safety.rcm_tolerance", "safety.lens_speed_max",
                                  "safety.roll_rate_max", "duration", "controller.tracking.profile.v_max"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_every_number_must_be_finite(path, bad):
    msg = _error(_with(path, bad))
    # the field is named by its last key (pydantic prints list indices too)
    assert path.split(".")[-1 if not path.split(".")[-1].isdigit() else -2] in msg and "finite" in msg


def test_a_start_outside_the_hard_insertion_band_is_refused():
    d = scenario_dict(safety={"insertion_min": 0.095, "insertion_max": 0.18})  # IV-C starts at l = 89 mm
    msg = _error(d)
    assert "initial insertion (89.0 mm)" in msg and "insertion_min" in msg


def test_a_lens_starting_inside_the_clearance_is_refused():
    d = scenario_dict(safety={"insertion_min": 0.02, "insertion_max": 0.18, "tissue_clearance": 0.05},
                      tissue={"kind": "plane", "point": [0, 0, -0.18]})  # lens at z = -0.15: 30 mm above
    assert "closer than safety.tissue_clearance (50.0 mm)" in _error(d)


@pytest.mark.parametrize("field, value", [("tissue_clearance", 1.0), ("tissue_clearance", 0.0), ("rcm_alarm", 0.5), ("rcm_tolerance", 0.01),
                                          ("lens_speed_max", 50.0), ("roll_rate_max", 100.0)])
def test_absurd_safety_limits_are_refused(field, value):
    d = scenario_dict(safety={"insertion_min": 0.02, "insertion_max": 0.18, field: value})
    assert f"safety.{field}" in _error(d)


# ------------------------------------------------------------------ types and syntax
def test_a_run_shorter_than_one_step_is_refused():
    assert "shorter than one control step" in _error(scenario_dict(duration=0.0009, dt=0.002))


def test_a_boolean_is_no_number():
    assert "duration: must be a number, not the boolean true" in _error(scenario_dict(duration=True))
    assert "rcm: must be a number" in _error(scenario_dict(rcm=[0.25, True, -0.061]))


@pytest.mark.parametrize("omega_pi", [[1, 2], None, "fast", math.nan])
def test_omega_pi_must_be_a_number(omega_pi):
    d = _with("instruments.0.trajectory.x.terms.0", {"amplitude": 0.005, "omega_pi": omega_pi})
    assert "omega_pi must be a finite number" in _error(d)


def test_duplicate_yaml_keys_are_refused(tmp_path):
    path = tmp_path / "twice.yaml"
    text = yaml.safe_dump(scenario_dict(), sort_keys=False)
    path.write_text(text + "duration: 5\n")
    with pytest.raises(ScenarioError, match=r"the key 'duration' is given twice"):
        load_scenario(path)


@pytest.mark.parametrize("content", [b"\xff\xfen\x00a\x00m\x00e\x00", b"\x89PNG\r\n\x1a\n\x00\x00\x00", b"name: \xe9t\xe9\n"])
def test_binary_or_non_utf8_files_name_the_file(tmp_path, content):
    path = tmp_path / "scenario.yaml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(path) in str(info.value) and "UTF-8" in str(info.value)


# ------------------------------------------------------------------ instrument names
@pytest.mark.parametrize("name, why", [("lens", "reserved"), ("track", "reserved"), ("a,b", "letter"),
                                       ("two\nlines", "letter"), ("", "letter")])
def test_instrument_names_that_would_corrupt_the_csv_are_refused(name, why):
    msg = _error(scenario_dict(instruments=[static_instrument(name, (0.258, -0.239, -0.216))]))
    assert "instruments.0.name" in msg and why in msg


def test_two_instruments_with_one_name_are_refused():
    tip = static_instrument("P1", (0.258, -0.239, -0.216))
    assert "the name 'P1' is used twice" in _error(scenario_dict(instruments=[tip, tip]))


def test_no_valid_name_collides_with_a_fixed_column(tmp_path):
    # derived from the columns a run really writes: every prefix of a tip-style column is refused
    from scopepilot.sim.loop import ClosedLoopSimulator
    from scopepilot.sim.timeseries import columns

    res = ClosedLoopSimulator(scenario_from_dict(scenario_dict(duration=0.01))).run()
    cols = columns(res.timeseries, [])
    suffixes = ("_u_px", "_v_px", "_d_px", "_depth_m", "_x_m", "_y_m", "_z_m")
    prefixes = {c[: -len(s)] for c in cols for s in suffixes if c.endswith(s)}
    assert prefixes == {"lens", "track"}
    for p in prefixes:
        with pytest.raises(ScenarioError):
            scenario_from_dict(scenario_dict(instruments=[static_instrument(p, (0.258, -0.239, -0.216))]))


# ------------------------------------------------------------------ units
def _alternatives(name: str):
    return [cls for cls, _ in CONTROLLERS.values()] if name == "alternatives" else []


def test_every_float_field_declares_its_unit():
    # units: mm scales the fields typed as lengths; a float without a unit could be a forgotten length
    assert unitless_float_fields(Scenario, resolve_models=_alternatives) == []


def test_mm_files_scale_every_length_of_the_alternatives_too():
    d = scenario_dict(units="mm", rcm=[250, -250, -61],
                      initial_flange_pose={"rotation": [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], "translation": [250, -250, 50]},
                      laparoscope={"length": 200}, tissue={"kind": "plane", "point": [0, 0, -250]},
                      controller={"kind": "space-vector"}, safety={"insertion_min": 20, "insertion_max": 180},
                      instruments=[static_instrument("P1", (258, -239, -216))],
                      alternatives={"aehr": {"definition": {"d_foc": 70, "edge_taper": 5},
                                             "safe_band": {"d_safe_min": 40, "d_safe_max": 150, "v_max": 100}},
                                    "ibvs": {"depth_estimate": 70, "v_max": 100}})
    sc = scenario_from_dict(d)
    aehr = sc.controller_params("aehr")
    assert aehr.definition.edge_taper == pytest.approx(0.005)  # was read as 5 m
    assert aehr.definition.d_foc == pytest.approx(0.07) and aehr.safe_band.v_max == pytest.approx(0.1)
    assert sc.controller_params("ibvs").depth_estimate == pytest.approx(0.07)
    assert sc.instruments[0].trajectory.x.offset == pytest.approx(0.258)
    assert aehr.eta_track == 1.0 and aehr.hand_eye.k_beta == 2.0  # dimensionless and 1/s: not scaled


def test_shipped_scenarios_still_load_in_si():
    ivc = builtin_scenario("IV-C")
    assert ivc.safety.tissue_clearance == pytest.approx(0.005)
    assert ivc.controller_params("aehr").definition.edge_taper == pytest.approx(0.005)
    np.testing.assert_allclose(ivc.rcm, IVC_SI["rcm"])
