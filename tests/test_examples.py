"""Every script in examples/ runs as a user would run it and prints the numbers it should."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(name: str, *args: str, cwd: Path) -> dict[str, str]:
    out = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, cwd=cwd,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    values = dict(re.findall(r"^(\w+) = (\S+)$", out.stdout, flags=re.M))
    assert values, out.stdout
    return values


def num(values: dict[str, str], key: str) -> float:
    return float(values[key])


def test_every_example_is_tested():
    assert {p.name for p in EXAMPLES.glob("*.py")} == {"own_arm.py", "recorded_tips.py", "custom_tissue.py"}


def test_own_arm_brings_a_still_tip_inside_r(tmp_path):
    v = run("own_arm.py", cwd=tmp_path)
    r, R = num(v, "r_px"), num(v, "R_px")
    assert num(v, "tip_start_px") > R  # it started beyond R: full speed
    assert r - 2.0 < num(v, "tip_end_px") <= r + 0.5  # and stopped at r (the law is still inside r)
    assert num(v, "lens_speed_max_m_s") == pytest.approx(0.2, abs=1e-4)  # V_max
    assert num(v, "rcm_error_max_m") < 1e-12
    assert 0.08 < num(v, "insertion_m") < 0.10
    assert num(v, "steps_cut") == 0


def test_recorded_tips_on_generated_tracks(tmp_path):
    v = run("recorded_tips.py", cwd=tmp_path)
    assert num(v, "frames") == 100 and num(v, "frames_without_tips") == 13 and num(v, "tips") == 174
    assert num(v, "control_steps") == 2000  # 500 Hz for 4 s
    assert 1200 < num(v, "tracking_steps") < 1800  # moving while a tip is beyond r
    assert num(v, "tracking_inside_r_steps") == 0  # never while every tip is inside r
    assert 0.05 < num(v, "lens_speed_max_m_s") <= 0.2 + 1e-9
    assert num(v, "lens_travel_m") > 0.02
    assert num(v, "rcm_error_max_m") < 1e-12
    assert 0 < num(v, "speed_limited_steps") < 2000
    assert num(v, "insertion_min_m") >= 0.02  # the hard band (safety.insertion_min of IV-C)


def test_recorded_tips_reads_a_track_csv(tmp_path):
    csv = tmp_path / "tips.csv"
    csv.write_text("frame,time_s,n_tips,tip_index,class_id,class_name,confidence,u_px,v_px,box_u_px\n"
                   "0,0.000,1,0,0,grasper,0.9,600.0,400.0,590\n"
                   "1,0.040,0,,,,,,,\n"
                   "2,0.080,2,0,0,grasper,0.8,320.0,240.0,310\n"
                   "2,0.080,2,1,1,scissors,0.7,330.0,250.0,320\n")
    v = run("recorded_tips.py", str(csv), cwd=tmp_path)
    assert num(v, "frames") == 3 and num(v, "frames_without_tips") == 1 and num(v, "tips") == 3
    assert num(v, "control_steps") == 60
    assert num(v, "tracking_steps") == 20  # only the first frame's tip is beyond r
    assert num(v, "tracking_inside_r_steps") == 0


def test_custom_tissue_bounds_the_depth_band_and_the_lens(tmp_path):
    v = run("custom_tissue.py", cwd=tmp_path)
    assert num(v, "tissue_distance_start_m") == pytest.approx(0.16, abs=1e-4)
    assert num(v, "band_upper_m") == pytest.approx(0.8 * num(v, "tissue_distance_m"), abs=2e-4)
    assert num(v, "insertion_after_zoom_m") == pytest.approx(num(v, "band_upper_m"), abs=1e-3)
    assert num(v, "clearance_after_push_m") == pytest.approx(0.005, abs=1e-6)
    assert v["insertion_limited"] == "True"
    assert num(v, "pan_path_m") == pytest.approx(0.06, abs=0.005)  # slid along the surface, not frozen
    assert num(v, "pan_end_offset_m") == pytest.approx(0.02, abs=0.003)
    assert num(v, "clearance_min_m") >= 0.005 - 1e-6
    assert num(v, "rcm_error_m") < 1e-12
