# Seed 000 Appendix D.2: YOLOv5s with Focus and BottleneckCSP, 608x608 input
# ("adaptive resize" letterboxes 640x480 to 608x608), 2 classes.
# Backbone as printed: Focus 32 (304x304), conv 64 s2 (152), BottleneckCSP 64,
# conv 128 s2 (76), 3x BottleneckCSP 128, conv 256 s2 (38), 3x BottleneckCSP 256,
# conv 512 s2 (19); then the YOLOv5 neck (SPP, PANet) and heads at 76x76, 38x38, 19x19.
# The seed prints 255-channel heads (3 x (5 + 80), the stock COCO head); a tip detector
# has C classes, and Ultralytics trains an anchor-free Detect head on the three scales.
# Train and export with `--imgsz 608`.
nc: 2
depth_multiple: 1.0
width_multiple: 1.0
backbone:
  - [-1, 1, Focus, [32, 3]] # 0-P1/2  304x304x32
  - [-1, 1, Conv, [64, 3, 2]] # 1-P2/4  152x152x64
  - [-1, 1, BottleneckCSP, [64]] # 2
  - [-1, 1, Conv, [128, 3, 2]] # 3-P3/8  76x76x128
  - [-1, 3, BottleneckCSP, [128]] # 4
  - [-1, 1, Conv, [256, 3, 2]] # 5-P4/16  38x38x256
  - [-1, 3, BottleneckCSP, [256]] # 6
  - [-1, 1, Conv, [512, 3, 2]] # 7-P5/32  19x19x512
  - [-1, 1, SPP, [512, [5, 9, 13]]] # 8
  - [-1, 1, BottleneckCSP, [512, False]] # 9
head:
  - [-1, 1, Conv, [256, 1, 1]]
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 6], 1, Concat, [1]] # cat backbone P4
  - [-1, 1, BottleneckCSP, [256, False]] # 13
  - [-1, 1, Conv, [128, 1, 1]]
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 4], 1, Concat, [1]] # cat backbone P3
  - [-1, 1, BottleneckCSP, [128, False]] # 17 (P3/8) 76x76
  - [-1, 1, Conv, [128, 3, 2]]
  - [[-1, 14], 1, Concat, [1]] # cat head P4
  - [-1, 1, BottleneckCSP, [256, False]] # 20 (P4/16) 38x38
  - [-1, 1, Conv, [256, 3, 2]]
  - [[-1, 10], 1, Concat, [1]] # cat head P5
  - [-1, 1, BottleneckCSP, [512, False]] # 23 (P5/32) 19x19
  - [[17, 20, 23], 1, Detect, [nc]] # Detect(P3, P4, P5)
