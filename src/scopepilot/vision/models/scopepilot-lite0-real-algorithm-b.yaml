# The Algorithm B setting that scopepilot-lite0-real.onnx and its float file carry
# (metadata scopepilot_algorithm_b; its card, scopepilot-lite0-real.md):
#   scopepilot export WEIGHTS ... --algorithm-b src/scopepilot/vision/models/scopepilot-lite0-real-algorithm-b.yaml
# It is AlgorithmBConfig.real(), the glint rejection that `scopepilot fit-algorithm-b` fitted
# on the training videos v01-v06, plus keep_conf 0.6: a detection of confidence >= 0.6 keeps its
# tip whatever the glint and min_share tests say (close-up polished Bipolar jaws look like a glint).
# keep_conf needs the detector's confidences, so it was chosen with the detector's earlier weights
# (L2, 192x320; the 448-px weights shipped since carry it unchanged) on the tuning video v07 (int8, NMS 0.5, conf 0.25) by a rule set before scoring: the highest recall among
# 0.4, 0.5, 0.6 with false tips <= 0.180 a frame and tip precision >= 0.793.
#   keep_conf   recall  tip precision  false tips/frame
#   none        0.628   0.803          0.170
#   0.4         0.672   0.788          0.199
#   0.5         0.672   0.798          0.188
#   0.6         0.639   0.800          0.176   <- chosen
# The same file works as a `track --config` or `detect-eval --config`.
perception:
  algorithm_b:
    k_size: 3
    tr_min: 128
    tr_max: 255
    ra_min: 0.02
    ra_max: 1.0
    threshold: fixed
    polarity: bright
    channel: achroma_frame
    dark_v: 24
    glint_reject: true
    glint_v_min: 220
    glint_s_max: 70
    glint_dilate: 4
    max_glint_share: 0.6
    min_share: 0.195
    keep_conf: 0.6
