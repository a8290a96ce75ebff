"""Shared fixtures."""

import pytest


@pytest.fixture(scope="session")
def shared_dir():
    from pathlib import Path

    return Path(__file__).resolve().parents[1].parent / "shared"
