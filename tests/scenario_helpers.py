"""Scenario helpers for the tests: scenarios built as data, in SI units."""

from __future__ import annotations

import copy
import math


#: IV-C of seed 001 in SI units, as a scenario-file dict (the tests derive variants from it).
IVC_SI = {
    "name": "test-IV-C",
    "units": "m",
    "robot": "ur3",
    "rcm": [0.25, -0.25, -0.061],
    "initial_flange_pose": {"rotation": [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], "translation": [0.25, -0.25, 0.05]},
    "laparoscope": {"length": 0.2},
    "roll_reference_deg": -90,
    "camera": {"width": 640, "height": 480, "hfov_deg": 70},
    "tissue": {"kind": "plane", "point": [0, 0, -0.25], "normal": [0, 0, 1]},
    "controller": {
        "kind": "space-vector",
        "tracking": {"profile": {"kind": "exponential", "r_px": 60, "R_px": 200, "v_max": 0.2, "K": 3}},
        "depth": {"L1": 0.05, "safety_ratio": 0.8},
    },
    "safety": {"insertion_min": 0.02, "insertion_max": 0.18},
    "duration": 1.0,
    "dt": 0.002,
    "instruments": [
        {"name": "P1", "trajectory": {"kind": "sinusoids",
                                      "x": {"offset": 0.258, "terms": [{"amplitude": 0.005, "omega": math.pi}]},
                                      "y": {"offset": -0.239, "terms": [{"amplitude": 0.005, "omega": 1.5 * math.pi,
                                                                          "function": "cos"}]},
                                      "z": {"offset": -0.216, "terms": [{"amplitude": 0.0005, "omega": 5 * math.pi}]}}},
    ],
}


def scenario_dict(**overrides) -> dict:
    """A deep copy of :data:`IVC_SI` with top-level keys replaced."""
    d = copy.deepcopy(IVC_SI)
    d.update(copy.deepcopy(overrides))
    return d


def static_instrument(name: str, xyz) -> dict:
    return {"name": name, "trajectory": {"kind": "sinusoids", "x": {"offset": float(xyz[0])},
                                         "y": {"offset": float(xyz[1])}, "z": {"offset": float(xyz[2])}}}
