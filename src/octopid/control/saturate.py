"""Saturation and angle wrapping shared by every controller kind (compiled, inlined).

``sat`` clips to ``[lo, hi]`` and says whether it clipped (the controllers set their
``Sat`` flag bits from it: ``SAT_THRUST_CMD``, ``SAT_TILT_REF``, ``SAT_MOMENT``);
``wrap_pi`` maps an angle to [-pi, pi).
"""

from __future__ import annotations

import math

from numba import njit

from ..flags import Sat

__all__ = ["SAT_THRUST_CMD", "SAT_TILT_REF", "SAT_MOMENT", "sat", "wrap_pi"]

SAT_THRUST_CMD = int(Sat.THRUST)
SAT_TILT_REF = int(Sat.TILT_REF)
SAT_MOMENT = int(Sat.MOMENT)


@njit(cache=True, error_model="numpy", inline="always")
def sat(v, lo, hi):
    """``(v clipped to [lo, hi], whether it was clipped)``; the bound itself counts as
    clipped, as Table 4's saturations do."""
    if v >= hi:
        return hi, True
    if v <= lo:
        return lo, True
    return v, False


@njit(cache=True, error_model="numpy", inline="always")
def wrap_pi(a):
    """The angle ``a`` (rad) wrapped to [-pi, pi)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))
