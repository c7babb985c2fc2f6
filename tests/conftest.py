"""Shared test fixtures. Real sample data lives in ../shared beside the repository."""

from pathlib import Path

import pytest

from slam_prior.io.shared_data import shared_dir as shared_data_dir

SHARED = shared_data_dir()


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"shared data folder {SHARED} not found")
    return SHARED
