"""The Lie group library a SlamSystem runs its SE3 exp / log / compose / inverse through.

pypose by default (slam_prior.geometry.lie); princeton-vl lietorch, optional, through
third_party_adapters/lietorch_backend.py. Chosen per system: nothing process-wide changes. The library
serves the system's motion prediction and the trajectory filler's interpolation; the closed-form
operations of the BA inner loop (`lie.matrix`, `lie.retract`, `lie.adjoint`) and the conversion of the
result to matrices are exact formulas written in torch and need no library.
"""

from __future__ import annotations

from slam_prior.errors import SlamPriorError
from slam_prior.geometry import lie

LIBRARIES = ("pypose", "lietorch")


def se3_library(name: str):
    """A namespace with exp / log / compose / inverse on `[..., 7]` poses, for "pypose" or "lietorch"."""
    if name == "pypose":
        return lie
    if name == "lietorch":
        from third_party_adapters import lietorch_backend

        lietorch_backend.require()
        return lietorch_backend
    raise SlamPriorError(f"unknown Lie group library {name!r}; use one of {LIBRARIES}")
