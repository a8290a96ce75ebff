"""Metrics of a closed-loop run, computed from its time series alone (SI units, pixels).

Every figure here can be recomputed from the written time series; the tests do so.
"""

from __future__ import annotations

import numpy as np

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.robot.dh import DHRobot
from scopepilot.robot.rcm import RcmGeometry


def lens_angular_speed(cam_R: np.ndarray, dt: float) -> np.ndarray:
    """Angular speed (rad/s) of the camera between consecutive steps, from its orientations (n, 3, 3)."""
    if len(cam_R) < 2:
        return np.zeros(0)
    rel = np.einsum("kji,kjl->kil", cam_R[:-1], cam_R[1:])  # R_kᵀ·R_k+1
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.arccos(cos) / dt


def compute_metrics(ts: dict[str, np.ndarray], camera: PinholeCamera, robot: DHRobot, geometry: RcmGeometry,
                    r_px: float, R_px: float, dt: float, insertion_band: tuple[float, float] = (0.0, np.inf),
                    d_foc: float = 0.08, eta_0: float = 0.15, tissue_clearance: float = 0.0) -> dict:
    """Metrics of one run.

    Keys
    ----
    duration_s, steps
        Simulated time and number of control steps.
    pixel_error_mean_px, pixel_error_p98_px
        Time-mean and 98th percentile of the tracking point's distance to the image centre.
    inside_R_fraction
        Fraction of steps in which every tip is inside the R circle.
    in_view_fraction
        Fraction of steps in which every tip projects inside the image.
    rcm_error_max_m
        Largest distance from the RCM to the shaft, recomputed from the arm's joints.
    camera_path_m
        Length of the lens path.
    joint_limit_violations
        Steps whose joints are outside the position limits or whose joint speed exceeds a limit.
    unreachable_steps
        Steps whose requested lens target was out of reach (the step was shortened or held).
    image_shake
        Time-mean of the camera's angular speed (rad/s): what the surgeon sees as a shaking image.
    roll_error_max_rad
        Largest |β| = |ψ − ψ_ref|, the roll of the image from its reference.
    insertion_violations
        Steps with the insertion depth outside the alert bounds (the safety layer's hard band).
    tissue_clearance_min_m
        Smallest shortest distance from the lens to the tissue surface over the run (m);
        negative when the lens entered the tissue.
    clearance_violations
        Steps whose lens is nearer the tissue than ``tissue_clearance`` (m), the safety limit.
    definition_band_fraction
        Fraction of steps whose object distance is in focus, ``|d_obj − d_foc| ≤ η_0·d_foc``.
    """
    steps = len(ts["t"])
    tip_uv = ts["tip_uv"]
    tip_d = ts["tip_d"]
    track_d = ts["track_d"]
    finite_track = track_d[np.isfinite(track_d)]
    with np.errstate(invalid="ignore"):
        inside_R = np.all(np.nan_to_num(tip_d, nan=np.inf) <= R_px, axis=1)
        in_view = np.all(camera.in_image(tip_uv), axis=1)
    q = ts["q"]
    rcm = np.array([geometry.rcm_error(robot.fkine(qk)) for qk in q]) if steps else np.zeros(0)
    p = ts["p_cam"]
    path = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if steps > 1 else 0.0
    outside = ~np.all((q >= robot.qlim[0] - 1e-9) & (q <= robot.qlim[1] + 1e-9), axis=1)
    too_fast = np.any(np.abs(ts["qd"]) > robot.qd_max * (1 + 1e-9), axis=1)
    omega = lens_angular_speed(ts["cam_R"], dt)
    l = ts["insertion"]
    lo, hi = insertion_band
    d_obj = ts["d_obj"]
    with np.errstate(invalid="ignore"):
        in_focus = np.abs(d_obj - d_foc) <= eta_0 * d_foc
    clearance = ts["tissue_clearance"]
    return {
        "duration_s": steps * dt,
        "steps": steps,
        "pixel_error_mean_px": float(finite_track.mean()) if finite_track.size else float("nan"),
        "pixel_error_p98_px": float(np.percentile(finite_track, 98)) if finite_track.size else float("nan"),
        "inside_R_fraction": float(inside_R.mean()) if steps else float("nan"),
        "in_view_fraction": float(in_view.mean()) if steps else float("nan"),
        "rcm_error_max_m": float(rcm.max()) if steps else float("nan"),
        "camera_path_m": path,
        "joint_limit_violations": int(np.sum(outside | too_fast)),
        "unreachable_steps": int(np.sum(ts["unreachable"])),
        "speed_limited_steps": int(np.sum(ts["speed_limited"])),
        "insertion_limited_steps": int(np.sum(ts["insertion_limited"])),
        "insertion_min_m": float(np.min(ts["insertion"])) if steps else float("nan"),
        "insertion_max_m": float(np.max(ts["insertion"])) if steps else float("nan"),
        "max_joint_speed_ratio": float(np.max(np.abs(ts["qd"]) / robot.qd_max)) if steps else float("nan"),
        "image_shake": float(omega.mean()) if omega.size else 0.0,
        "roll_error_max_rad": float(np.max(np.abs(ts["roll_error"]))) if steps else float("nan"),
        "insertion_violations": int(np.sum((l < lo - 1e-12) | (l > hi + 1e-12))),
        "tissue_clearance_min_m": float(np.min(clearance)) if steps else float("nan"),
        "clearance_violations": int(np.sum(clearance < tissue_clearance - 1e-9)),
        "definition_band_fraction": float(np.mean(in_focus)) if steps else float("nan"),
        "r_px": r_px,
        "R_px": R_px,
    }
