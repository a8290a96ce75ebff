"""The live perception source moves a frame's tips with the lens' own motion since the capture.

A fake perception process stands for the worker: the lens rotates between the capture and
the period that uses the result, and the observation must show the tips where the new pose
sees them, once per frame for the latency statistics.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from scopepilot.camera import PinholeCamera
from scopepilot.runtime.live import LiveStats
from scopepilot.runtime.sources import ProcessSource, compensate_ego_motion
from scopepilot.runtime.states import MotionMode, State

CAM = PinholeCamera.from_hfov(640, 480, math.radians(70))


class FakeProcess:
    """A perception process whose next result is set by the test."""

    def __init__(self) -> None:
        self.next = None

    def latest(self):
        msg, self.next = self.next, None
        return msg

    def alive(self) -> bool:
        return True

    def frame(self, msg):
        return None


def _result(frame: int, capture_time: float, uv) -> SimpleNamespace:
    uv = np.asarray(uv, float)
    return SimpleNamespace(frame=frame, capture_time=capture_time, uv=uv, error=None, confidence=np.ones(len(uv)),
                           priority=np.zeros(len(uv), int), detected=len(uv))


def _lens(rotation_deg_about_y: float, position=(0.0, 0.0, 0.0)) -> SimpleNamespace:
    a = math.radians(rotation_deg_about_y)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    T[:3, 3] = position
    return SimpleNamespace(lens=SimpleNamespace(base_T_cam=T))


def _periods(source, process, poses, result_at, result):
    """Run ``source`` over periods ``(t, measured)``; the result arrives at ``result_at``."""
    out = []
    for t, measured in poses:
        if abs(t - result_at) < 1e-9:
            process.next = result
        out.append(source.observe(t, measured))
    return out


def test_a_late_result_is_moved_to_where_the_lens_sees_the_tip_now():
    tip = np.array([0.012, -0.004, 0.08])  # base frame = the lens at capture; 8 cm away, the depth given
    seen = CAM.project(tip[None])
    process = FakeProcess()
    source = ProcessSource(process, CAM, ego_motion_depth=0.08)
    # the lens turns 0.05°/period (2 ms) and slides: 100 ms later the result arrives, 4 periods after that used
    poses = [(0.002 * k, _lens(0.05 * k, (0.00004 * k, 0.0, 0.0))) for k in range(60)]
    obs = _periods(source, process, poses, result_at=0.002 * 50, result=_result(7, 0.0, seen))
    now = poses[-1][1].lens.base_T_cam
    truth = CAM.project(((tip - now[:3, 3]) @ now[:3, :3])[None])
    assert np.linalg.norm(seen - truth) > 20.0  # without the compensation the law would act 20+ px off
    np.testing.assert_allclose(obs[-1].uv, truth, atol=1e-6)
    # each period a new object, but the same frame, capture time and image data
    assert obs[-1] is not obs[-2] and obs[-1].frame == obs[-2].frame == 7 and obs[-1].capture_time == 0.0


def test_without_a_depth_or_without_the_capture_pose_the_tips_are_as_perceived():
    seen = np.array([[400.0, 250.0]])
    process = FakeProcess()
    source = ProcessSource(process, CAM, ego_motion_depth=None)
    obs = _periods(source, process, [(0.0, _lens(0.0)), (0.1, _lens(5.0))], result_at=0.1, result=_result(1, 0.0, seen))
    np.testing.assert_array_equal(obs[-1].uv, seen)
    # a capture older than the pose history (1 s) is not moved: its pose is unknown
    source = ProcessSource(process, CAM, ego_motion_depth=0.08)
    poses = [(1.5 + 0.01 * k, _lens(0.1 * k)) for k in range(20)]
    obs = _periods(source, process, poses, result_at=poses[-1][0], result=_result(2, 0.2, seen))
    np.testing.assert_array_equal(obs[-1].uv, seen)
    compensated = compensate_ego_motion(seen, CAM, _lens(0.0).lens.base_T_cam, _lens(1.9).lens.base_T_cam, 0.08)
    assert np.linalg.norm(compensated - seen) > 5.0  # so the test above would see a move


def test_the_capture_to_command_latency_counts_each_frame_once():
    process = FakeProcess()
    source = ProcessSource(process, CAM, ego_motion_depth=0.08)
    stats = LiveStats()
    seen = np.array([[350.0, 260.0]])
    for k in range(30):
        t = 0.002 * k
        if k in (5, 20):
            process.next = _result(k, t - 0.05, seen)
        obs = source.observe(t, _lens(0.02 * k))
        stats.period(SimpleNamespace(t=t, compute_s=0.0005, observation=obs, mode=MotionMode.TRACK, measured=None,
                                     state=State.TRACKING, qd=None))
    assert len(stats.capture_to_command_s) == 2
    np.testing.assert_allclose(stats.capture_to_command_s, 0.0505)


def test_the_setup_turns_the_compensation_on_for_a_camera_on_the_arm_and_refuses_a_bad_depth():
    import sys
    from pathlib import Path

    import pytest

    sys.path.insert(0, str(Path(__file__).parent))
    from test_runtime_run import twin_dict

    from scopepilot.runtime.setup import SetupError, setup_from_dict

    d = twin_dict()
    assert setup_from_dict(d).camera.ego_depth == 0.08  # the twin: the camera is on the arm
    d["camera"]["source"], d["camera"]["scenario"] = "clip.mp4", None
    assert setup_from_dict(d).camera.ego_depth is None  # a recording does not move with the arm
    d["camera"]["ego_motion_depth"] = 0.05
    assert setup_from_dict(d).camera.ego_depth == 0.05
    for bad, says in ((3.0, "a depth in [0.005, 1] m"), ("far", "a depth in metres, auto or none")):
        d["camera"]["ego_motion_depth"] = bad
        with pytest.raises(SetupError, match=r"camera\.ego_motion_depth: " + says.replace("[", r"\[").replace(".", r"\.")):
            setup_from_dict(d)
