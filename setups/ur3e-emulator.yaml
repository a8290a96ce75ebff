# scopepilot emulate ur --host 127.0.0.2 --robot ur3e        (in one shell: the UR controller emulator)
# scopepilot run --config setups/ur3e-emulator.yaml --console 0 --duration 20   (in another; press enable)
#
# The live path through the real UR driver (ur-rtde) without an arm: `scopepilot emulate ur` speaks
# RTDE, runs ur-rtde's uploaded control script and answers the dashboard on 127.0.0.2, its UR3e
# standing where IV-D starts (the scope vertical, 89 mm through the trocar). The camera is the
# digital twin, rendered every frame from the joints the emulator reports. A UR arm starts where it
# stands (no initial joints here: they are read at connect and checked against the trocar and the
# band). A real arm never enables itself: enable from the console page (--console) or the pedal.
# On a real UR3e: set host to the controller's address; the driver reads the arm's factory
# calibration from its port 30001 at connect (docs/hardware.md).
name: ur3e-emulator
units: m
backend:
  kind: ur
  robot: ur3e                # e-Series: 500 Hz (control.rate_hz must agree)
  host: 127.0.0.2
  ur:
    command: speedj
    acceleration: 8.0        # rad/s², speedJ's leading joint (a slow ramp adds tracking lag)
    stale_after_s: 0.05      # a timestamp frozen this long is a lost link
camera:
  source: digital-twin
  intrinsics: cameras/twin-640x480.yaml
  fps: 30
  scenario: IV-D
  perception: detector
  tracks: {hold_s: 0.3}
trocar:
  rcm: [0.25, -0.25, -0.061]
  scope_length: 0.2
  scope_angle_deg: 0
  roll_reference_deg: -90
tissue: {kind: plane, point: [0, 0, -0.25], normal: [0, 0, 1]}
cavity: {L1: 0.05, safety_ratio: 0.8}   # the band [L1, λ·r] the safety layer keeps, for every controller
controller:
  kind: space-vector
  tracking:
    weighting: equal
    profile: {kind: exponential, r_px: 60, R_px: 200, v_max: 0.2, K: 3}
  depth:
    zoom: {enabled: true, speed: 0.01, min_clearance: 0.03}
limits:
  insertion_min: 0.02
  insertion_max: 0.18
  tissue_clearance: 0.005
  lens_speed_max: 0.5
control:
  rate_hz: ur-e-series       # 500 Hz, the UR3e controller's cycle
  watchdog_s: 0.05           # the controller stops the script 50 ms after the last command or kick
  jog_speed: 0.01
supervisor:
  stale_frame_s: 0.2
  lost_tips_hold_s: 0.5
  lost_tips_disable_s: 5.0
operator:
  required: [console]
