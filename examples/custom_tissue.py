"""A custom tissue model: a bowel loop (a horizontal cylinder) under the scope.

Any class with the three methods of :class:`scopepilot.robot.safety.TissueSurface` is a
tissue model:

- ``distance_along(origin, direction)``: how far the tissue is along a ray (m; ``inf`` when
  the ray misses it); the depth band plans with it (``r(θ, φ)`` from the trocar along the
  shaft);
- ``clearance(point)``: the shortest signed distance from a point to the surface (m,
  positive on the cavity side); the safety layer keeps the lens ``tissue_clearance`` away
  by this measure, for every motion, sideways ones included;
- ``outward_normal(point)``: the direction in which the clearance grows fastest; the safety
  layer pushes a target that came too near back out along it.

Three phases on a simulated UR3: (1) the space-vector controller zooms in on a tip lying
on the tissue and stops at the depth band's upper edge ``λ·r``; (2) the operator jogs the
lens straight at the tissue, and the safety layer stops it at the clearance; (3) the
operator pans sideways over the curved surface, and the lens slides along it, never nearer.

Run::

    python examples/custom_tissue.py
"""

from __future__ import annotations

import math

import numpy as np

from scopepilot import Pilot, PinholeCamera, RcmGeometry, SafetyLimits
from scopepilot.robot import UR3


class TissueCylinder:
    """The outside of an infinite cylinder of ``radius`` (m) about the line through ``centre`` along ``axis``."""

    def __init__(self, centre, axis, radius: float) -> None:
        self.centre = np.asarray(centre, dtype=float)
        self.axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
        self.radius = float(radius)

    def _radial(self, point: np.ndarray) -> np.ndarray:
        v = np.asarray(point, dtype=float) - self.centre
        return v - (v @ self.axis)[..., None] * self.axis  # the part perpendicular to the axis

    def distance_along(self, origin: np.ndarray, direction: np.ndarray) -> float:
        o, d = self._radial(origin), np.asarray(direction, dtype=float)
        d = d - (d @ self.axis) * self.axis
        a, b, c = float(d @ d), float(o @ d), float(o @ o) - self.radius**2
        if a < 1e-18 or b * b - a * c < 0:
            return math.inf  # parallel to the axis, or passing beside the cylinder
        t = (-b - math.sqrt(b * b - a * c)) / a
        return t if t > 0 else math.inf

    def clearance(self, point: np.ndarray):
        d = np.linalg.norm(self._radial(point), axis=-1) - self.radius
        return float(d) if np.ndim(d) == 0 else d

    def outward_normal(self, point: np.ndarray) -> np.ndarray:
        v = self._radial(point)
        n = float(np.linalg.norm(v))
        return v / n if n > 0 else np.array([0.0, 0.0, 1.0])


ur3 = UR3()
flange = ur3.fkine(ur3.home)  # shaft pointing down (-z)
trocar = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)  # lens 10 cm through the trocar
lens0 = trocar.lens_state(flange)
bowel = TissueCylinder(centre=lens0.p_cam + 0.09 * lens0.z_eef, axis=[1.0, 0.0, 0.0], radius=0.03)  # 60 mm ahead
camera = PinholeCamera.from_hfov(640, 480, math.radians(70))
pilot = Pilot(ur3, trocar, camera, tissue=bowel, limits=SafetyLimits(tissue_clearance=0.005))
dt = 0.002

# (1) the controller: a tip on the tissue, well inside r, zooms in until the band's upper edge λ·r
tip = lens0.p_cam + 0.06 * lens0.z_eef + np.array([0.002, 0.0, 0.0])
r0 = pilot.measure().tissue_distance  # trocar to tissue along the shaft: 100 mm + 60 mm
for _ in range(4000):
    step = pilot.step(pilot.see(tip), dt)
m = pilot.measure()
l_hi = pilot.params.depth.safety_ratio * m.tissue_distance
print(f"tissue_distance_start_m = {r0:.4f}")
print(f"tissue_distance_m = {m.tissue_distance:.4f}")
print(f"band_upper_m = {l_hi:.4f}")
print(f"insertion_after_zoom_m = {m.scope.insertion:.4f}")

# (2) the operator pushes the lens at the tissue at 3 cm/s for 3 s: it stops at the clearance
closest = math.inf
for _ in range(1500):
    step = pilot.jog([0.0, 0.0, 0.03], dt)
    closest = min(closest, bowel.clearance(pilot.measure().lens.p_cam))
print(f"clearance_after_push_m = {bowel.clearance(pilot.measure().lens.p_cam):.6f}")
print(f"insertion_limited = {step.plan.insertion_limited}")

# (3) ... then pans across the bowel (camera x is across its axis here): 2 cm/s one way for 1 s, then back
#     over the ridge for 2 s; the lens slides over the curved surface, pushed out where it would come nearer
start = pilot.measure().lens.p_cam.copy()
path = 0.0
for k in range(1500):
    before = pilot.measure().lens.p_cam
    pilot.jog([-0.02 if k < 500 else 0.02, 0.0, 0.0], dt)
    after = pilot.measure().lens.p_cam
    path += float(np.linalg.norm(after - before))
    closest = min(closest, bowel.clearance(after))
print(f"pan_path_m = {path:.4f}")
print(f"pan_end_offset_m = {np.linalg.norm(pilot.measure().lens.p_cam - start):.4f}")
print(f"clearance_min_m = {closest:.6f}")
print(f"rcm_error_m = {pilot.measure().lens.rcm_error:.2e}")
