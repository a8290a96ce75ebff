"""The control thread's real-time scheduling (control.realtime_priority): applied, restored, or refused in words."""

from __future__ import annotations

import os
import threading

import pytest

from scopepilot.runtime.realtime import realtime_thread
from scopepilot.runtime.setup import SetupError, setup_from_dict

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="SCHED_FIFO is Linux only")


def _in_thread(fn):
    out = {}
    t = threading.Thread(target=lambda: out.update(fn()))
    t.start()
    t.join(10)
    return out


def test_the_thread_runs_fifo_inside_the_block_and_normal_after_it():
    def body():
        with realtime_thread(7) as got:
            inside = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
        return {"got": got, "inside": inside, "after": os.sched_getscheduler(0)}

    out = _in_thread(body)
    if out["got"].startswith("normal ("):  # not root, no CAP_SYS_NICE: the refusal says how to grant it
        assert "CAP_SYS_NICE" in out["got"] and out["inside"][0] == os.SCHED_OTHER
    else:
        assert out["got"] == "SCHED_FIFO 7" and out["inside"] == (os.SCHED_FIFO, 7)
    assert out["after"] == os.SCHED_OTHER


def test_a_refused_priority_runs_on_under_the_normal_scheduler_and_says_why(monkeypatch):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with realtime_thread(20) as got:
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert got.startswith("normal (control.realtime_priority needs root or CAP_SYS_NICE")


@pytest.mark.parametrize("value", [0, 100, 1.5])
def test_a_priority_out_of_range_names_the_field(value):
    import yaml
    from pathlib import Path

    data = yaml.safe_load((Path(__file__).resolve().parents[2] / "setups" / "digital-twin-ur3.yaml").read_text())
    data["control"]["realtime_priority"] = value
    with pytest.raises(SetupError, match=r"control\.realtime_priority"):
        setup_from_dict(data)


def _camera_setup(control_priority, camera_priority, source="video.mp4"):
    import yaml
    from pathlib import Path

    data = yaml.safe_load((Path(__file__).resolve().parents[2] / "setups" / "digital-twin-ur3.yaml").read_text())
    data["camera"] = {"source": source, "intrinsics": "cameras/twin-640x480.yaml",
                      "realtime_priority": camera_priority}
    data["control"]["realtime_priority"] = control_priority
    data["operator"] = {"required": ["console"]}
    return data


@pytest.mark.parametrize("control", [None, 10, 5])
def test_perception_may_not_outrank_the_control_loop(control):
    with pytest.raises(SetupError, match=r"camera\.realtime_priority \(10\) must be below control\.realtime_priority"):
        setup_from_dict(_camera_setup(control, 10))


def test_perception_below_the_control_loop_is_accepted_and_the_twin_refuses_it():
    s = setup_from_dict(_camera_setup(20, 10))
    assert (s.control.realtime_priority, s.camera.realtime_priority) == (20, 10)
    with pytest.raises(SetupError, match=r"camera: realtime_priority: the digital twin renders"):
        twin = _camera_setup(20, 10, source="digital-twin")
        twin["camera"]["scenario"] = "IV-D"
        setup_from_dict(twin)


def test_the_set_up_heap_is_frozen_for_the_run_and_returned_after_it():
    """A full collection during the run must not walk the modules and set-up (a 50–90 ms pause
    with MuJoCo and the console loaded: longer than the 50 ms control watchdog)."""
    import gc

    from scopepilot.runtime.realtime import frozen_heap

    garbage = [[i] for i in range(1000)]
    before = gc.get_freeze_count()
    with frozen_heap() as n:
        assert n >= 1000  # what existed, garbage-to-be included
        made = [[i] for i in range(10)]
        del garbage[:]  # freed by reference counting, as anywhere
        gc.collect()
        assert n - 1010 <= gc.get_freeze_count() <= n  # a collection in the block does not take them back
    assert gc.get_freeze_count() == before == 0
    assert made
