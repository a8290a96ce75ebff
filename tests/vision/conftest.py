"""Shared assets: generated frames and the detector trained on them."""

import os
import tempfile
from pathlib import Path

import pytest

from scopepilot.vision import SYNTHETIC_MODEL
from scopepilot.vision.synthetic import render_frame

# Ultralytics must never reach the network or write into $HOME during tests
os.environ.setdefault("YOLO_OFFLINE", "1")
os.environ.setdefault("YOLO_CONFIG_DIR", str(Path(tempfile.gettempdir()) / "scopepilot-ultralytics"))


@pytest.fixture(scope="session")
def synthetic_model() -> Path:
    """The detector trained on the synthetic generator (the shipped default is trained on renders)."""
    assert SYNTHETIC_MODEL.is_file(), f"model missing: {SYNTHETIC_MODEL}"
    return SYNTHETIC_MODEL


@pytest.fixture(scope="session")
def frames():
    """Generated 640×480 frames with known tips (seeds disjoint from the training set's)."""
    return [render_frame(5_000_000 + s) for s in range(12)]
