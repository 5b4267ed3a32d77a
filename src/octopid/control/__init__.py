"""Per-axis flight controllers: classic PID (eq. 24, 26, 28) and Expert PID (Algorithm 1).

The numerics are compiled numba kernels over packed float64 rows (see :mod:`.axis`); the
classes :class:`PID` and :class:`ExpertPID` are thin wrappers that call the same kernels.
Everything :mod:`.axis` exports (the row layout constants, ``axis_update``, the pack
functions) is re-exported here.
"""

from . import axis as _axis
from .axis import *  # noqa: F403  (the row layout: one list, axis.__all__)
from .expert import ExpertPID
from .pid import PID

__all__ = ["PID", "ExpertPID", *_axis.__all__]
