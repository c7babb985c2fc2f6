"""SE3 operations through princeton-vl lietorch (https://github.com/princeton-vl/lietorch), optional.

Same data layout as slam_prior.geometry.lie ([tx, ty, tz, qx, qy, qz, qw], tangent [v, ω]). Only
imported by `slam_prior.slam.se3_library.se3_library("lietorch")`, for a SlamSystem whose config names
it. The PyPI package named `lietorch` is an unrelated project; `require()` tells them apart.
"""

from __future__ import annotations

from slam_prior.errors import SlamPriorError


def _lietorch():
    try:
        import lietorch
    except ImportError:
        raise SlamPriorError(
            "lie_library 'lietorch' needs princeton-vl lietorch (build it from "
            "https://github.com/princeton-vl/lietorch); or use the default lie_library 'pypose'"
        ) from None
    if not hasattr(lietorch, "SE3"):
        raise SlamPriorError(
            "the installed `lietorch` is not princeton-vl lietorch (no SE3 group); uninstall it and build "
            "https://github.com/princeton-vl/lietorch, or use the default lie_library 'pypose'"
        )
    return lietorch


def require() -> None:
    """Raise SlamPriorError unless princeton-vl lietorch imports."""
    _lietorch()


def exp(xi):
    return _lietorch().SE3.exp(xi).data


def log(T):
    return _lietorch().SE3(T).log()


def compose(A, B):
    SE3 = _lietorch().SE3
    return (SE3(A) * SE3(B)).data


def inverse(T):
    return _lietorch().SE3(T).inv().data
