"""Shared fixtures of the clinical tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from clinical_blobs import VIDEO_LENGTHS, blob_positions, write_video

REPO = Path(__file__).resolve().parents[2]
ENDOVIS = REPO / ".." / "shared" / "data" / "endovis15-pose"


@pytest.fixture(scope="session")
def endovis_dir() -> Path:
    if not (ENDOVIS / "train_labels").is_dir():
        pytest.skip(f"EndoVis'15 labels not found at {ENDOVIS.resolve()} (../shared beside the repo)")
    return ENDOVIS


@pytest.fixture(scope="session")
def blob_videos(tmp_path_factory) -> tuple[Path, dict[str, list]]:
    """Three small MJPG videos (20, 30, 40 frames; one in a subfolder) and their true discs."""
    root = tmp_path_factory.mktemp("videos")
    truth = {}
    for i, (name, n) in enumerate(VIDEO_LENGTHS.items()):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        truth[name] = blob_positions(n, seed=i)
        write_video(root / name, truth[name])
    return root, truth
