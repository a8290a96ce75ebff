"""Shared assets: generated frames and the shipped model."""

import os
import tempfile
from pathlib import Path

import pytest

from scopepilot.vision import SHIPPED_MODEL
from scopepilot.vision.synthetic import render_frame

# Ultralytics must never reach the network or write into $HOME during tests
os.environ.setdefault("YOLO_OFFLINE", "1")
os.environ.setdefault("YOLO_CONFIG_DIR", str(Path(tempfile.gettempdir()) / "scopepilot-ultralytics"))


@pytest.fixture(scope="session")
def shipped_model() -> Path:
    assert SHIPPED_MODEL.is_file(), f"shipped model missing: {SHIPPED_MODEL}"
    return SHIPPED_MODEL


@pytest.fixture(scope="session")
def frames():
    """Generated 640×480 frames with known tips (seeds disjoint from the training set's)."""
    return [render_frame(5_000_000 + s) for s in range(12)]
