"""Your own arm in about ten lines: a UR5e's D-H table, a scope through a trocar, one Pilot.

A UR5e (Universal Robots' published standard D-H parameters) holds a 35 cm laparoscope
whose lens is 10 cm through the trocar. An instrument tip sits still at the lower right
of the image; the space-vector controller turns the scope about the trocar until the tip
is inside the inner radius ``r``. The arm is simulated: pass a real driver's backend as
``Pilot``'s first argument instead of the model to run the same code on the arm.

Run::

    python examples/own_arm.py
"""

import math

import numpy as np

from scopepilot import Pilot, PinholeCamera, RcmGeometry, URTypeRobot

pi = math.pi
ur5e = URTypeRobot("ur5e", alpha=[pi / 2, 0, 0, pi / 2, -pi / 2, 0], a=[0, -0.425, -0.3922, 0, 0, 0],
                   d=[0.1625, 0, 0, 0.1333, 0.0997, 0.0996], offset=[0] * 6,
                   qlim=[[-2 * pi] * 6, [2 * pi] * 6], qd_max=[pi] * 6)
q0 = np.array([0.0, -pi / 2, pi / 2, -pi / 2, -pi / 2, 0.0])  # scope pointing down
flange = ur5e.fkine(q0)
trocar = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)  # lens 10 cm through the trocar
camera = PinholeCamera.from_hfov(640, 480, math.radians(70))
pilot = Pilot(ur5e, trocar, camera, q0=q0)

tip = (pilot.measure().lens.base_T_cam @ [0.035, 0.025, 0.08, 1.0])[:3]  # 8 cm ahead, lower right
start = camera.distance_from_centre(pilot.see(tip))[0]
steps = [pilot.step(pilot.see(tip), dt=0.002) for _ in range(1500)]  # 3 s at 500 Hz

end = camera.distance_from_centre(pilot.see(tip))[0]
profile = pilot.params.tracking.profile
print(f"r_px = {profile.r_px:.1f}")
print(f"R_px = {profile.R_px:.1f}")
print(f"tip_start_px = {start:.1f}")
print(f"tip_end_px = {end:.1f}")
print(f"rcm_error_max_m = {max(s.lens.rcm_error for s in steps):.2e}")
print(f"lens_speed_max_m_s = {max(np.linalg.norm(s.command.p_cam_dot) for s in steps):.4f}")
print(f"insertion_m = {pilot.measure().scope.insertion:.4f}")
print(f"steps_cut = {sum(s.plan.fraction < 1 for s in steps)}")
