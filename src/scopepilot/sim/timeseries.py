"""The time series of a run as a CSV table: one row per control step, units in the column names."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from scopepilot.outputs import atomic_path


def columns(ts: dict[str, np.ndarray], tip_names: list[str]) -> dict[str, np.ndarray]:
    """Flatten the simulator's arrays into named 1-D columns (SI units and pixels)."""
    cols: dict[str, np.ndarray] = {"t_s": ts["t"]}
    for j in range(6):
        cols[f"q{j + 1}_rad"] = ts["q"][:, j]
    for j in range(6):
        cols[f"qd{j + 1}_rad_s"] = ts["qd"][:, j]
    for k, ax in enumerate("xyz"):
        cols[f"lens_{ax}_m"] = ts["p_cam"][:, k]
    cols["roll_psi_rad"] = ts["psi"]
    cols["roll_error_rad"] = ts["roll_error"]
    cols["insertion_m"] = ts["insertion"]
    cols["tissue_distance_m"] = ts["tissue_distance"]
    if "tissue_clearance" in ts:  # shortest lens-to-tissue distance (the safety layer's measure)
        cols["tissue_clearance_m"] = ts["tissue_clearance"]
    cols["rcm_error_m"] = ts["rcm_error"]
    for i, name in enumerate(tip_names):
        cols[f"{name}_u_px"] = ts["tip_uv"][:, i, 0]
        cols[f"{name}_v_px"] = ts["tip_uv"][:, i, 1]
        cols[f"{name}_d_px"] = ts["tip_d"][:, i]
        cols[f"{name}_depth_m"] = ts["tip_depth"][:, i]
        for k, ax in enumerate("xyz"):
            cols[f"{name}_{ax}_m"] = ts["tip_world"][:, i, k]
    cols["track_u_px"] = ts["track_uv"][:, 0]
    cols["track_v_px"] = ts["track_uv"][:, 1]
    cols["track_d_px"] = ts["track_d"]
    cols["object_distance_m"] = ts["d_obj"]
    for k, ax in enumerate("xyz"):
        cols[f"lens_cmd_v{ax}_m_s"] = ts["v_cmd"][:, k]
    for k, ax in enumerate("xyz"):
        cols[f"v_track_cam_{ax}_m_s"] = ts["v_track_cam"][:, k]
    cols["axial_speed_m_s"] = ts["axial_speed"]
    cols["step_fraction"] = ts["fraction"]
    cols["unreachable"] = ts["unreachable"].astype(int)
    cols["speed_limited"] = ts["speed_limited"].astype(int)
    cols["insertion_limited"] = ts["insertion_limited"].astype(int)
    cols["zoom_mode"] = ts["zoom"]
    for key in ("held", "detections", "tips_held"):  # the vision loop's: camera held (nothing seen), tips detected, tips held
        if key in ts:
            cols[key] = np.asarray(ts[key]).astype(int)
    return cols


def write_csv(path: Path, cols: dict[str, np.ndarray]) -> None:
    """Write named columns as CSV (``%.9g``; NaN written as ``nan``), whole or not at all.

    The table goes to a temporary file beside ``path`` that is renamed onto it once complete:
    a failure half-way (disk full) leaves no file cut mid-row, and the error propagates.
    """
    names = list(cols)
    data = np.column_stack([np.asarray(cols[n], dtype=float) for n in names]) if names else np.zeros((0, 0))
    with atomic_path(Path(path)) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.9g")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a time-series CSV back into named float columns."""
    with open(path, newline="") as fh:
        names = next(csv.reader(fh))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}
