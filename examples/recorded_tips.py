"""A controller on recorded tips: a track CSV in, the commands and the arm's motion out.

Reads instrument tips per frame from the CSV that ``scopepilot track video.mp4 --csv
tips.csv`` writes (columns ``frame, time_s, n_tips, confidence, u_px, v_px``; one row per
tip, a frame without tips is one row with ``n_tips = 0``). Without a file it writes and
reads one of generated pixel tracks: one instrument drifting from the centre to the image's
corner and back, a second one still near the centre, and half a second where the detector
misses both.

The recording is replayed open loop: the tips move as recorded whatever the scope does
(they were filmed by another camera), so this shows what the controller commands and what
the safety layer lets the arm do, not whether the view re-centres (``own_arm.py`` closes the
loop). A simulated UR3 holds the scope in scenario IV-C's geometry; the control runs at
500 Hz and each frame's tips are held until the next frame, as a live loop does.

Run::

    python examples/recorded_tips.py [tips.csv]
"""

from __future__ import annotations

import csv
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from scopepilot import Pilot
from scopepilot.sim.scenario import builtin_scenario

FPS = 25.0


def write_generated_tracks(path: Path, width: int, height: int, seconds: float = 4.0) -> None:
    """Two instruments' pixel tracks at 25 frames/s in the ``scopepilot track`` CSV format."""
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["frame", "time_s", "n_tips", "tip_index", "confidence", "u_px", "v_px"])
        for k in range(int(seconds * FPS)):
            t = k / FPS
            if 2.0 <= t < 2.5:  # the detector misses both tips for half a second
                out.writerow([k, f"{t:.3f}", 0, "", "", "", ""])
                continue
            s = math.sin(math.pi * t / seconds)  # 0 → 1 → 0: out to the corner and back
            tips = [(width / 2 + 0.42 * width * s, height / 2 + 0.40 * height * s, 0.9),
                    (width / 2 - 20.0, height / 2 + 10.0, 0.7)]
            for i, (u, v, c) in enumerate(tips):
                out.writerow([k, f"{t:.3f}", len(tips), i, c, f"{u:.2f}", f"{v:.2f}"])


def read_track_csv(path: Path) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Frames ``(time (s), tips (N, 2) px, confidences (N,))`` in time order."""
    frames: dict[int, tuple[float, list, list]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            t, uv, conf = frames.setdefault(int(row["frame"]), (float(row["time_s"]), [], []))
            if int(row["n_tips"]) > 0:
                uv.append((float(row["u_px"]), float(row["v_px"])))
                conf.append(float(row["confidence"] or 1.0))
    return [(t, np.array(uv, float).reshape(-1, 2), np.array(conf, float)) for _, (t, uv, conf) in sorted(frames.items())]


def main(argv: list[str]) -> None:
    scenario = builtin_scenario("IV-C")
    pilot = Pilot.from_scenario(scenario)  # a simulated UR3, IV-C's trocar, camera, tissue, limits, controller
    cam, dt = pilot.camera, scenario.dt
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(argv[0]) if argv else Path(tmp) / "tips.csv"
        if not argv:
            write_generated_tracks(path, cam.width, cam.height)
        frames = read_track_csv(path)

    r_px = pilot.params.tracking.profile.r_px
    p0 = pilot.measure().lens.p_cam
    steps = []
    tracking = inside_but_moving = 0
    for k, (t, uv, conf) in enumerate(frames):
        t_next = frames[k + 1][0] if k + 1 < len(frames) else t + 1.0 / FPS
        for _ in range(max(1, round((t_next - t) / dt))):  # hold this frame's tips until the next frame
            step = pilot.step(uv, dt, confidence=conf)
            steps.append(step)
            moving = np.linalg.norm(step.command.v_track_cam) > 0
            tracking += moving
            d = cam.distance_from_centre(uv) if len(uv) else np.zeros(0)
            inside_but_moving += moving and len(uv) > 0 and bool(np.all(d < r_px))
    lens = pilot.measure().lens
    print(f"frames = {len(frames)}")
    print(f"frames_without_tips = {sum(len(uv) == 0 for _, uv, _ in frames)}")
    print(f"tips = {sum(len(uv) for _, uv, _ in frames)}")
    print(f"control_steps = {len(steps)}")
    print(f"tracking_steps = {tracking}")
    print(f"tracking_inside_r_steps = {inside_but_moving}")
    print(f"lens_speed_max_m_s = {max(np.linalg.norm(s.command.p_cam_dot) for s in steps):.4f}")
    print(f"lens_travel_m = {np.linalg.norm(lens.p_cam - p0):.4f}")
    print(f"rcm_error_max_m = {max(s.lens.rcm_error for s in steps):.2e}")
    # the recorded tip stays out at the corner whatever the scope does, so the scope keeps turning and,
    # its lens drawn back towards the trocar, the arm's joint speed limits scale the steps down
    print(f"speed_limited_steps = {sum(s.plan.speed_limited for s in steps)}")
    print(f"insertion_min_m = {min(s.measured.scope.insertion for s in steps):.4f}")


if __name__ == "__main__":
    main(sys.argv[1:])
