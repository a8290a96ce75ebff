"""The issue-20 report: under aehr and ibvs the lens entered a tilted tissue and the run said ok."""

import pytest

from scenario_helpers import scenario_dict, static_instrument
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.sim.scenario import scenario_from_dict

TILTED = {"kind": "plane", "point": [0.3014, -0.25, -0.1223], "normal": [-0.6428, 0.0, 0.7660]}


@pytest.mark.parametrize("robot", ["ur3", "mycobot_pro600"])
@pytest.mark.parametrize("controller", ["space-vector", "aehr", "ibvs"])
def test_no_controller_takes_the_lens_into_a_tilted_tissue(controller, robot):
    d = scenario_dict(tissue=TILTED, instruments=[static_instrument("tip", (0.393, -0.25, -0.266))], duration=3.0,
                      safety={"insertion_min": 0.02, "insertion_max": 0.18, "tissue_clearance": 0.005})
    m = ClosedLoopSimulator(scenario_from_dict(d), robot=robot, controller=controller).run().metrics
    # the report measured aehr 13.7 mm and ibvs 1.1 mm *beyond* the surface, with status ok and no metric
    assert m["tissue_clearance_min_m"] >= 0.005 - 1e-9
    assert m["clearance_violations"] == 0 and m["status"] == "ok"


def test_a_run_that_breaks_the_clearance_says_so():
    # the metric is computed from the lens path alone: a lens path through the tissue is counted and warned about
    import numpy as np

    from scopepilot.sim.metrics import compute_metrics

    sim = ClosedLoopSimulator(scenario_from_dict(scenario_dict(duration=0.02)))
    res = sim.run()
    ts = dict(res.timeseries)
    ts["tissue_clearance"] = np.linspace(0.01, -0.002, len(ts["t"]))
    m = compute_metrics(ts, camera=sim.camera, robot=sim.robot, geometry=sim.geometry, r_px=60, R_px=200,
                        dt=0.002, tissue_clearance=0.005)
    assert m["tissue_clearance_min_m"] == pytest.approx(-0.002)
    assert m["clearance_violations"] == int(np.sum(ts["tissue_clearance"] < 0.005 - 1e-9)) > 0
