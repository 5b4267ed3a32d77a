"""The compiled per-axis dispatcher ``axis_update`` and the row layout (re-exported).

A per-axis controller (classic PID, paper eq. 24, 26, 28, or Expert PID, paper Sec. 3.1 and
Algorithm 1) is described by two plain float64 arrays so that single runs, batch runs and the
Python wrappers (:class:`~octopid.control.PID`, :class:`~octopid.control.ExpertPID`) call the
very same compiled numerics:

* a parameter row of length :data:`NPAR`, built by :func:`pack_classic` or :func:`pack_expert`;
* a state row of length :data:`NST`, created by :func:`new_state` and updated in place.

The layouts are documented in :mod:`octopid.control.layout` (index constants, a leaf
module); the packing and validation live in :mod:`octopid.control.pack`.
"""

from __future__ import annotations

from numba import njit

from ..jit import step_jit_inline
from .expert import _expert_step
from .layout import (
    AW,
    C1,
    C2,
    C3,
    C4,
    DERIV,
    E1,
    E2,
    EI,
    EPS,
    FORCE_RULE,
    ILIM,
    K1,
    K2,
    K3,
    K4,
    K5,
    KD,
    KI,
    KP,
    M1,
    M2,
    NPAR,
    NST,
    NSTEP,
    RESOLUTION,
    RULE,
    RULE3,
    TIER,
    TYPE,
    UMAX,
    UMIN,
    UPREV,
    YPREV,
)
from .pack import new_state, pack_classic, pack_expert
from .pid import _pid_step

__all__ = [
    "NPAR", "NST", "TYPE", "KP", "KI", "KD", "UMIN", "UMAX", "DERIV", "AW", "ILIM", "M1", "M2",
    "C1", "C2", "C3", "C4", "K1", "K2", "K3", "K4", "K5", "EPS", "RESOLUTION", "RULE3",
    "FORCE_RULE", "E1", "E2", "EI", "UPREV", "NSTEP", "YPREV", "RULE", "TIER",
    "axis_update", "axis_step", "pack_classic", "pack_expert", "new_state",
]


@step_jit_inline
def axis_step(par, st, k, e, y, ts):
    """Advance one per-axis controller by one sample and return ``u(t)``.

    Dispatches on ``par[k, TYPE]``: ``1.0`` runs the Expert PID (Algorithm 1,
    :func:`octopid.control.expert._expert_update`), anything else the classic PID
    (eq. 24, :func:`octopid.control.pid._pid_update`).

    Parameters
    ----------
    par : numpy.ndarray, shape (m, NPAR)
        Parameter rows from :func:`pack_classic` / :func:`pack_expert`.
    st : numpy.ndarray, shape (m, NST)
        State rows; row ``k`` is updated in place.
    k : int
        The row (axis) to advance.
    e : float
        Tracking error ``e(t) = r(t) - y(t)``.
    y : float
        Measurement ``y(t)``; used only with derivative on measurement (may be NaN else).
    ts : float
        Sample time, ``> 0``.

    Returns
    -------
    float
        Control output ``u(t)`` after the output limits.
    """
    if par[k, TYPE] == 1.0:
        return _expert_step(par, st, k, e, y, ts)
    return _pid_step(par, st, k, e, y, ts)


@njit(cache=True, error_model="numpy")
def axis_update(par, st, e, y, ts):
    """:func:`axis_step` on one 1-D parameter row (:data:`NPAR`) and state row (:data:`NST`)."""
    return axis_step(par.reshape((1, par.shape[0])), st.reshape((1, st.shape[0])), 0, e, y, ts)
