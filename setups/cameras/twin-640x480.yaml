# Intrinsics of the digital twin's endoscope camera: IV-D's 640×480 at a 70° horizontal field of view.
# A calibration's output (fu, fv, u0, v0, distortion) replaces this file; the setups refer to it.
width: 640
height: 480
hfov_deg: 70
distortion: [0, 0, 0, 0, 0]   # OpenCV k1 k2 p1 p2 k3: the rendered view has none
