# Seed 001 Table II: YOLOv3 with a Darknet-53 backbone on 640x480 input, 2 classes.
# Backbone as printed: conv 32, conv 64 s2 + 1 residual, conv 128 s2 + 2, conv 256 s2 + 8,
# conv 512 s2 + 8, conv 1024 s2 + 4 residual blocks (Bottleneck args [c, shortcut, groups,
# kernels [1, 3], expansion 0.5]: a 1x1 halving then a 3x3, as Darknet-53).
# Three scales, as printed: at 640x480 the heads see 20x15 (stride 32), 40x30 (16) and
# 80x60 (8); Table II's last Yolo row prints 40x30x21, a typo for 80x60x21 (DESIGN.md §4).
# Difference from the seed: Ultralytics trains only anchor-free heads, so each scale ends
# in Detect (4 box + 2 class channels per cell) instead of 3 anchors x (5 + 2) = 21.
# Train with `--imgsz 640` and export with `--export-imgsz 480,640`: the ONNX model then takes
# the 640x480 frame unpadded and its heads are exactly 80x60, 40x30 and 20x15.
nc: 2
depth_multiple: 1.0
width_multiple: 1.0
backbone:
  - [-1, 1, Conv, [32, 3, 1]] # 0  640x480x32
  - [-1, 1, Conv, [64, 3, 2]] # 1-P1/2  320x240x64
  - [-1, 1, Bottleneck, [64, True, 1, [1, 3], 0.5]] # 2  residual block
  - [-1, 1, Conv, [128, 3, 2]] # 3-P2/4  160x120x128
  - [-1, 2, Bottleneck, [128, True, 1, [1, 3], 0.5]] # 4  2x residual block
  - [-1, 1, Conv, [256, 3, 2]] # 5-P3/8  80x60x256
  - [-1, 8, Bottleneck, [256, True, 1, [1, 3], 0.5]] # 6  8x residual block
  - [-1, 1, Conv, [512, 3, 2]] # 7-P4/16  40x30x512
  - [-1, 8, Bottleneck, [512, True, 1, [1, 3], 0.5]] # 8  8x residual block
  - [-1, 1, Conv, [1024, 3, 2]] # 9-P5/32  20x15x1024
  - [-1, 4, Bottleneck, [1024, True, 1, [1, 3], 0.5]] # 10  4x residual block
head:
  # convolutional block on 20x15
  - [-1, 1, Bottleneck, [1024, False, 1, [1, 3], 0.5]]
  - [-1, 1, Conv, [512, 1, 1]]
  - [-1, 1, Conv, [1024, 3, 1]]
  - [-1, 1, Conv, [512, 1, 1]]
  - [-1, 1, Conv, [1024, 3, 1]] # 15 (P5/32) -> Yolo 20x15

  # multiscale block: upsample, route to the 40x30 backbone stage, convolutions
  - [-2, 1, Conv, [256, 1, 1]]
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 8], 1, Concat, [1]]
  - [-1, 1, Bottleneck, [512, False, 1, [1, 3], 0.5]]
  - [-1, 1, Bottleneck, [512, False, 1, [1, 3], 0.5]]
  - [-1, 1, Conv, [256, 1, 1]]
  - [-1, 1, Conv, [512, 3, 1]] # 22 (P4/16) -> Yolo 40x30

  # multiscale block: upsample, route to the 80x60 backbone stage, convolutions
  - [-2, 1, Conv, [128, 1, 1]]
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 6], 1, Concat, [1]]
  - [-1, 1, Bottleneck, [256, False, 1, [1, 3], 0.5]]
  - [-1, 2, Bottleneck, [256, False, 1, [1, 3], 0.5]] # 27 (P3/8) -> Yolo 80x60

  - [[27, 22, 15], 1, Detect, [nc]] # three Yolo layers: 80x60, 40x30, 20x15
