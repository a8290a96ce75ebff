"""Random scenarios on every controller and both arms: what the CSV shows must respect the hard limits.

A property test with a fixed budget (issue 20): tissue planes tilted at random and convex
organs, one to three instruments moving at random, every controller, both arms. From each
run's ``timeseries.csv`` alone: the lens keeps its tissue clearance (shortest distance),
the insertion stays in the hard band, the joints stay inside their limits, and the metrics
agree. A scenario with a NaN anywhere is refused before it runs.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenario_helpers import scenario_dict
from scopepilot.robot.registry import get_robot
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.sim.scenario import ScenarioError, scenario_from_dict
from scopepilot.sim.timeseries import columns, read_csv, write_csv

RCM = np.array([0.25, -0.25, -0.061])
LENS0 = np.array([0.25, -0.25, -0.15])  # IV-C's initial lens: 89 mm down the vertical shaft


@st.composite
def tissues(draw):
    """A plane through a point 12–60 mm below the initial lens, tilted up to 50°, or an organ below it."""
    gap = draw(st.floats(0.012, 0.06))
    if draw(st.booleans()):
        tilt = math.radians(draw(st.floats(0.0, 50.0)))
        az = draw(st.floats(0.0, 2 * math.pi))
        normal = [-math.sin(tilt) * math.cos(az), -math.sin(tilt) * math.sin(az), math.cos(tilt)]
        point = (LENS0 - gap * np.array(normal)).tolist()
        return {"kind": "plane", "point": point, "normal": normal}
    radius = draw(st.floats(0.02, 0.08))
    offset = draw(st.floats(-0.03, 0.03))
    centre = [LENS0[0] + offset, LENS0[1] - offset, LENS0[2] - gap - radius]
    return {"kind": "sphere", "centre": centre, "radius": radius}


@st.composite
def instruments(draw):
    out = []
    for i in range(draw(st.integers(1, 3))):
        axes = {}
        for k, ax in enumerate("xyz"):
            centre = [0.25, -0.25, -0.215][k] + draw(st.floats(-0.04, 0.04))
            amp = draw(st.floats(0.0, 0.03))
            axes[ax] = {"offset": centre, "terms": [{"amplitude": amp, "omega": draw(st.floats(0.5, 6.0)),
                                                     "phase": draw(st.floats(0.0, 6.28))}]}
        out.append({"name": f"T{i}", "trajectory": {"kind": "sinusoids", **axes}})
    return out


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(tissue=tissues(), tips=instruments(), clearance=st.floats(0.002, 0.01),
       controller=st.sampled_from(["space-vector", "aehr", "ibvs"]), robot=st.sampled_from(["ur3", "mycobot_pro600"]))
def test_random_scenarios_respect_the_hard_limits_in_the_csv(tmp_path_factory, tissue, tips, clearance, controller,
                                                               robot):
    d = scenario_dict(tissue=tissue, instruments=tips, duration=0.6,
                      safety={"insertion_min": 0.02, "insertion_max": 0.18, "tissue_clearance": clearance})
    sc = scenario_from_dict(d)
    res = ClosedLoopSimulator(sc, robot=robot, controller=controller).run()
    assert res.error is None
    path = tmp_path_factory.mktemp("fuzz") / "timeseries.csv"
    write_csv(path, columns(res.timeseries, [i.name for i in sc.instruments]))
    csv = read_csv(path)

    lens = np.stack([csv["lens_x_m"], csv["lens_y_m"], csv["lens_z_m"]], axis=1)
    assert np.min(sc.tissue.clearance(lens)) >= clearance - 1e-6  # CSV rounding: 9 significant digits
    np.testing.assert_allclose(csv["tissue_clearance_m"], sc.tissue.clearance(lens), atol=1e-6)
    assert np.all((csv["insertion_m"] >= 0.02 - 1e-9) & (csv["insertion_m"] <= 0.18 + 1e-9))
    arm = get_robot(robot)
    q = np.stack([csv[f"q{j + 1}_rad"] for j in range(6)], axis=1)
    assert np.all((q >= arm.qlim[0] - 1e-7) & (q <= arm.qlim[1] + 1e-7))
    assert res.metrics["clearance_violations"] == 0 and res.metrics["joint_limit_violations"] == 0
    assert res.metrics["tissue_clearance_min_m"] == pytest.approx(np.min(csv["tissue_clearance_m"]), abs=1e-6)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(which=st.sampled_from(["tissue", "tip", "rcm", "safety", "controller"]), bad=st.sampled_from([math.nan, math.inf,
                                                                                                    -math.inf]))
def test_a_scenario_with_a_non_finite_number_is_refused(which, bad):
    d = scenario_dict()
    if which == "tissue":
        d["tissue"]["point"][2] = bad
    elif which == "tip":
        d["instruments"][0]["trajectory"]["y"]["terms"][0]["omega"] = bad
    elif which == "rcm":
        d["rcm"][0] = bad
    elif which == "safety":
        d["safety"]["rcm_alarm"] = bad
    else:
        d["controller"]["tracking"]["profile"]["K"] = bad
    with pytest.raises(ScenarioError, match="finite"):
        scenario_from_dict(d)
