"""SE3 helpers: exp/log round trip, composition against matrices, the explicit adjoint."""

import numpy as np
import pytest
import torch

from slam_prior.errors import SlamPriorError
from slam_prior.geometry import lie


def _random_poses(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    xi = torch.randn(n, 6, generator=g, dtype=torch.float64) * 0.7
    return lie.exp(xi), xi


def test_exp_log_round_trip():
    T, xi = _random_poses(8)
    np.testing.assert_allclose(lie.log(T).numpy(), xi.numpy(), atol=1e-10)


def test_compose_and_inverse_match_matrices():
    A, _ = _random_poses(5, 1)
    B, _ = _random_poses(5, 2)
    AB = lie.matrix(lie.compose(A, B))
    np.testing.assert_allclose(AB.numpy(), (lie.matrix(A) @ lie.matrix(B)).numpy(), atol=1e-12)
    eye = lie.matrix(lie.compose(A, lie.inverse(A)))
    np.testing.assert_allclose(eye.numpy(), np.tile(np.eye(4), (5, 1, 1)), atol=1e-12)


def test_from_matrix_round_trip():
    T, _ = _random_poses(4, 3)
    np.testing.assert_allclose(lie.matrix(lie.from_matrix(lie.matrix(T))).numpy(), lie.matrix(T).numpy(),
                               atol=1e-12)


def test_adjoint_moves_a_right_perturbation_to_the_left():
    T, _ = _random_poses(6, 4)
    g = torch.Generator().manual_seed(5)
    xi = torch.randn(6, 6, generator=g, dtype=torch.float64) * 0.3
    right = lie.compose(T, lie.exp(xi))
    left = lie.compose(lie.exp(torch.einsum("nab,nb->na", lie.adjoint(T), xi)), T)
    np.testing.assert_allclose(lie.matrix(right).numpy(), lie.matrix(left).numpy(), atol=1e-10)


def test_hat_is_the_cross_product():
    a, b = np.array([0.3, -1.2, 2.0]), np.array([1.5, 0.2, -0.7])
    out = lie.hat(torch.tensor(a)) @ torch.tensor(b)
    np.testing.assert_allclose(out.numpy(), np.cross(a, b), atol=1e-12)


def test_unknown_lie_library_is_rejected():
    from slam_prior.slam.se3_library import se3_library

    with pytest.raises(SlamPriorError, match="Lie group library 'sophus'"):
        se3_library("sophus")


def test_matrix_matches_pypose():
    import pypose as pp

    T, _ = _random_poses(5, 6)
    np.testing.assert_allclose(lie.matrix(T).numpy(), pp.SE3(T).matrix().numpy(), atol=1e-12)


def test_lietorch_is_optional_and_chosen_per_system():
    import importlib.util

    from slam_prior.slam import SlamConfig, SlamSystem

    if importlib.util.find_spec("lietorch") is not None:
        pytest.skip("a lietorch package is installed here")
    with pytest.raises(SlamPriorError, match="princeton-vl"):
        SlamSystem(SlamConfig(lie_library="lietorch"))
    assert SlamSystem().se3 is lie  # a later system is not affected: nothing process-wide was switched


def test_the_core_does_not_import_third_party_adapters():
    import subprocess
    import sys

    code = ("import sys, slam_prior.slam, slam_prior.pipeline; "
            "sys.exit(any(m.startswith('third_party_adapters') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_retract_matches_exp_then_compose():
    g = torch.Generator().manual_seed(3)
    T = lie.exp(torch.randn(20, 6, generator=g, dtype=torch.float64))
    for scale in (1.0, 1e-3, 1e-5, 0.0):  # both branches of the small-angle series
        xi = scale * torch.randn(20, 6, generator=g, dtype=torch.float64)
        torch.testing.assert_close(lie.retract(T, xi), lie.compose(lie.exp(xi), T), rtol=0, atol=1e-12)
