"""Helpers shared by the depth-prior tests: the golden data folder and a one-thread torch setting."""

from __future__ import annotations

import importlib.util

import pytest
import torch

from slam_prior.io.shared_data import shared_dir

METRIC3D = shared_dir() / "metric3d"


def golden_weights_module():
    """golden_weights.py from ../shared/metric3d, imported by path (skips the test when absent)."""
    path = METRIC3D / "golden_weights.py"
    if not path.is_file():
        pytest.skip(f"golden data folder {METRIC3D} not found")
    spec = importlib.util.spec_from_file_location("golden_weights", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def golden_state(variant: str) -> dict:
    """The deterministic official-format state dict for 'small', 'large' or 'giant2'."""
    return golden_weights_module().golden_state_dict(str(METRIC3D / f"manifest_vit_{variant}.json"))


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """Run the module on one intra-op thread: on a shared 2-core machine, spinning threads cost far more."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
