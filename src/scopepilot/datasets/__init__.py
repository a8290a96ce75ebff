"""Labelled real frames (Pascal VOC, COCO, YOLO) converted into the project's YOLO detection layout.

One module per concern:

- :mod:`~scopepilot.datasets.records` — a frame (image, its own size in px, boxes in px
  with class names, group key) and the one error type;
- :mod:`~scopepilot.datasets.image_size` — a frame's size from its file's header;
- :mod:`~scopepilot.datasets.voc`, :mod:`~scopepilot.datasets.coco`,
  :mod:`~scopepilot.datasets.yolo` — the readers;
- :mod:`~scopepilot.datasets.classes` — the explicit class mapping (``--classes``);
- :mod:`~scopepilot.datasets.boxes` — boxes clipped to their frame, zero-area ones dropped;
- :mod:`~scopepilot.datasets.split` — the split by group (video), never by frame;
- :mod:`~scopepilot.datasets.layout` — the YOLO writer (images, labels, data.yaml, import.json);
- :mod:`~scopepilot.datasets.importer` — the whole import: read, check, map, split, write.
"""
