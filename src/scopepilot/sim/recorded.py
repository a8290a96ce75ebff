"""Replay recorded instrument motion: image tracks of real tips → scenario waypoints (DESIGN.md §10).

EndoVis'15 (``../shared/data/endovis15-pose``) labels real instrument tips in image
coordinates (720×576 px, 25 frames/s, about one frame in five labelled). To drive the
simulator with that motion, each labelled tip position is back-projected into the base
scenario's *initial* camera at a fixed depth: the tip then moves, for a camera that stays
where it started, exactly as it moved in the recording (same pixel path, same speeds and
pauses). The recording's camera intrinsics are not published; the replay assumes the
target camera's field of view, which maps normalised image coordinates one to one.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from scopepilot.sim.loop import initial_joints
from scopepilot.robot.registry import get_robot
from scopepilot.sim.scenario import Scenario

ENDOVIS_FPS = 25.0


def endovis_track(labels: Path, tool: str) -> tuple[np.ndarray, int, int]:
    """``(track, width, height)``: rows ``(t, u, v)`` (s, px) of one tool's HeadPoint in a label file.

    ``tool`` is an EndoVis id (``tool1`` … ``tool4``) or its class name (``right clasper`` …).
    """
    from scopepilot.clinical.sources.base import Unit
    from scopepilot.clinical.sources.endovis import ID_CLASSES, read

    rec = read(Unit(kind="endovis", path=str(labels), name=Path(labels).name, width=None, height=None),
               progress=lambda n: None)
    name = ID_CLASSES.get(tool, tool)
    sel = rec.class_index == rec.class_names.index(name) if name in rec.class_names else np.zeros(0, bool)
    if sel.sum() < 2:
        present = [c for i, c in enumerate(rec.class_names) if np.count_nonzero(rec.class_index == i) >= 2]
        ids = {v: k for k, v in ID_CLASSES.items()}
        raise ValueError(f"--tool: {tool!r} is labelled in fewer than two frames of {labels}; tools there: "
                         + ", ".join(f"{ids.get(c, c)} ({c})" for c in present))
    frames, u, v = rec.frame[sel], rec.u[sel], rec.v[sel]
    order = np.argsort(frames, kind="stable")
    frames, u, v = frames[order], u[order], v[order]
    keep = np.concatenate([[True], np.diff(frames) > 0])  # one position per frame (duplicate labels: first)
    t = (frames[keep] - frames[keep][0]) / ENDOVIS_FPS
    return np.stack([t, u[keep], v[keep]], axis=1), rec.width, rec.height


def track_to_waypoints(track: np.ndarray, width: int, height: int, scenario: Scenario, depth: float,
                       robot: str | None = None) -> np.ndarray:
    """Waypoints ``(t, x, y, z)`` (s, m, base frame) that the scenario's initial camera sees as ``track``."""
    geometry = scenario.geometry()
    arm = get_robot(robot or scenario.robot)
    base_T_cam = geometry.lens_state(arm.fkine(initial_joints(scenario, arm))).base_T_cam
    f_rec = 0.5 * width / math.tan(0.5 * math.radians(scenario.camera.hfov_deg))
    x = (track[:, 1] - 0.5 * width) / f_rec
    y = (track[:, 2] - 0.5 * height) / f_rec
    cam_p = np.stack([x * depth, y * depth, np.full(len(x), depth)], axis=1)
    world = cam_p @ base_T_cam[:3, :3].T + base_T_cam[:3, 3]
    return np.column_stack([track[:, 0], world])


def replay_scenario(base: Scenario, waypoints: dict[str, np.ndarray], name: str, source: str) -> dict:
    """A scenario dict (SI units) with the base's geometry and controllers and the given instruments."""
    raw = base.model_dump(mode="json")
    raw["name"] = name
    raw["description"] = f"Recorded instrument motion replayed in the geometry of {base.name}."
    raw["source"] = source
    raw["instruments"] = [{"name": n, "trajectory": {"kind": "waypoints", "interpolation": "linear",
                                                     "points": [[round(float(c), 6) for c in row] for row in w]}}
                          for n, w in waypoints.items()]
    raw["duration"] = float(max(w[-1, 0] for w in waypoints.values()))
    return raw
