# Scenario HO-3: held out from detector training (not a published scenario). Lengths in mm and speeds in mm/s (converted to SI on load); angles in degrees where the key says _deg.
name: HO-3
description: "Two instruments off to the side of the trocar axis, over tissue at a depth under the RCM that no training scene has: the held-out validation scene of the shipped detector, far from every training scene in the geometry relative to the RCM (docs/rendering.md)."
source: "scopepilot: validation data only; tissue depth under the RCM, tip offsets from it and trajectories at least 30 mm from those of every training scene (tests/test_scenario.py)"
units: mm
robot: ur3
rcm: [320, -300, -20]
initial_flange_pose:     # pointing down, lens 90 mm below the RCM
  rotation: [[0, -1, 0], [-1, 0, 0], [0, 0, -1]]
  translation: [320, -300, 90]
laparoscope:
  length: 200             # L, flange to lens [R]: the seed gives none (DESIGN.md section 10)
  scope_angle_deg: 0
roll_reference_deg: -90   # psi_ref [R]: aligns B.4 with the printed initial pose (DESIGN.md section 2)
camera: {width: 640, height: 480, hfov_deg: 70}
tissue:                   # the seed gives no tissue; a plane below every tip [R]
  kind: plane
  point: [0, 0, -242]
  normal: [0, 0, 1]
controller:
  kind: space-vector
  tracking:
    weighting: equal
    profile: {kind: exponential, r_px: 60, R_px: 200, v_max: 200, K: 3}   # v_max in mm/s
  depth:
    L1: 50              # L_1: smallest insertion keeping the lens in the cavity [R]
    safety_ratio: 0.8   # λ
    zoom: {enabled: true, speed: 10, min_clearance: 30}
alternatives:             # parameters of the other controllers (--controller aehr|ibvs); r, R, V_max, K come from above
  aehr:
    eta_track: 1.0
    eta_def: 1.5            # > eta_track (C.17)
    eta_safe: 2.0           # > eta_track (C.19)
    definition: {d_foc: 95, eta_0: 0.15}   # focus distance [R]: the seed gives none; chosen near this scene's tip depth
    safe_band: {d_safe_min: 40, d_safe_max: 150}   # alert bounds = safety.insertion_min/max
    hand_eye: {mode: coordination, k_beta: 2.0, omega_max: 0.5, beta_0: 0.02}
  ibvs:
    gain: 2.0               # 1/s
    depth: "true"           # or "estimate" with depth_estimate (mm)
    depth_estimate: 95
safety:
  insertion_min: 20
  insertion_max: 180
  tissue_clearance: 5
  lens_speed_max: 500
duration: 10              # s
dt: 0.002                 # s: the 500 Hz cycle of a UR e-series
instruments:
  - name: P1
    trajectory:
      kind: sinusoids
      x: {offset: 280, terms: [{amplitude: 9, omega_pi: 0.9, function: cos}]}
      y: {offset: -275, terms: [{amplitude: 7, omega_pi: 1.1, function: sin}]}
      z: {offset: -205, terms: [{amplitude: 5, omega_pi: 0.6, function: sin}]}
  - name: P2
    trajectory:
      kind: sinusoids
      x: {offset: 300, terms: [{amplitude: 6, omega_pi: 1.2, function: sin}]}
      y: {offset: -255, terms: [{amplitude: 9, omega_pi: 0.7, function: cos}]}
      z: {offset: -210, terms: [{amplitude: 4, omega_pi: 1.0, function: cos}]}
