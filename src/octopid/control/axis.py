"""Packed per-axis controller rows and the compiled dispatcher ``axis_update``.

A per-axis controller (classic PID, paper eq. 24, 26, 28, or Expert PID, paper Sec. 3.1 and
Algorithm 1) is described by two plain float64 arrays so that single runs, batch runs and the
Python wrappers (:class:`~octopid.control.PID`, :class:`~octopid.control.ExpertPID`) call the
very same compiled numerics:

* a parameter row of length :data:`NPAR`, built by :func:`pack_classic` or :func:`pack_expert`;
* a state row of length :data:`NST`, created by :func:`new_state` and updated in place.

Parameter row layout (index constants exported by this module)::

    TYPE=0        0.0 classic PID, 1.0 Expert PID
    KP=1 KI=2 KD=3
    UMIN=4 UMAX=5 output limits (-inf / +inf = off)
    DERIV=6       0 derivative of the error, 1 derivative on measurement -(y - y_prev)/ts
    AW=7          anti-windup: 0 none, 1 clamp |ki*e_i| <= ILIM, 2 conditional integration
    ILIM=8        integral-term limit used by AW=1
    M1=9 M2=10    error thresholds of the expert rules
    C1..C4=11..14 rule-1 tier gains
    K1..K5=15..19 rule 2/4/5 gains
    EPS=20        rule-5 threshold
    RESOLUTION=21 0 "last" (Algorithm 1 as printed), 1 "first" (first matching rule acts)
    RULE3=22      0 "printed" (e*de<0 and de*de1>0) or e==0, 1 "grouped" e*de<0 and (...)
    23            reserved (0.0)

State row layout::

    E1=0 e(t-1)   E2=1 e(t-2)   EI=2 integral e_i   UPREV=3 u(t-1)   NSTEP=4 steps taken
    YPREV=5 previous measurement   RULE=6 rule that set u (0 none)   TIER=7 rule-1 tier (0 none)

The sample time ``ts`` is not part of the row; it is passed to :func:`axis_update`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

__all__ = [
    "NPAR",
    "NST",
    "TYPE",
    "KP",
    "KI",
    "KD",
    "UMIN",
    "UMAX",
    "DERIV",
    "AW",
    "ILIM",
    "M1",
    "M2",
    "C1",
    "C2",
    "C3",
    "C4",
    "K1",
    "K2",
    "K3",
    "K4",
    "K5",
    "EPS",
    "RESOLUTION",
    "RULE3",
    "E1",
    "E2",
    "EI",
    "UPREV",
    "NSTEP",
    "YPREV",
    "RULE",
    "TIER",
    "axis_update",
    "pack_classic",
    "pack_expert",
    "new_state",
]

# ---------------------------------------------------------------- parameter row layout
NPAR = 24
TYPE = 0
KP = 1
KI = 2
KD = 3
UMIN = 4
UMAX = 5
DERIV = 6
AW = 7
ILIM = 8
M1 = 9
M2 = 10
C1 = 11
C2 = 12
C3 = 13
C4 = 14
K1 = 15
K2 = 16
K3 = 17
K4 = 18
K5 = 19
EPS = 20
RESOLUTION = 21
RULE3 = 22
_M1_INDEX = M1  # aliases: pack_expert's arguments M1, M2 shadow the index constants
_M2_INDEX = M2

# -------------------------------------------------------------------- state row layout
NST = 8
E1 = 0
E2 = 1
EI = 2
UPREV = 3
NSTEP = 4
YPREV = 5
RULE = 6
TIER = 7

_DERIV_CODES = {"error": 0.0, "measurement": 1.0}
_AW_CODES = {"none": 0.0, "clamp": 1.0, "conditional": 2.0}
_RESOLUTION_CODES = {"last": 0.0, "first": 1.0}
_RULE3_CODES = {"printed": 0.0, "grouped": 1.0}


# ------------------------------------------------------------------------ validation
def _show(value) -> str:
    """Render a user value for an error message (strings quoted, numbers plain)."""
    return repr(value) if isinstance(value, str) else str(value)


def _number(name: str, value, *, positive: bool = False) -> float:
    """Return ``value`` as a float, or raise one ValueError naming ``name``.

    Accepts finite numbers ``>= 0`` (``> 0`` with ``positive=True``).
    """
    expected = "a finite number > 0" if positive else "a finite number >= 0"
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {_show(value)}; expected {expected}") from None
    if not math.isfinite(x) or x < 0.0 or (positive and x == 0.0):
        raise ValueError(f"{name}: got {_show(value)}; expected {expected}")
    return x


def _option(name: str, value, codes: dict[str, float]) -> float:
    if not isinstance(value, str) or value not in codes:
        choices = ", ".join(repr(c) for c in codes)
        raise ValueError(f"{name}: got {_show(value)}; expected one of {choices}")
    return codes[value]


def _limits(value) -> tuple[float, float]:
    expected = "a pair (umin, umax) with umin < umax (None or -inf/inf for no limit)"
    try:
        lo, hi = value
        lo = -math.inf if lo is None else float(lo)
        hi = math.inf if hi is None else float(hi)
    except (TypeError, ValueError):
        raise ValueError(f"output_limits: got {value!r}; expected {expected}") from None
    if math.isnan(lo) or math.isnan(hi) or not lo < hi:
        raise ValueError(f"output_limits: got {value!r}; expected {expected}")
    return lo, hi


def _integrator_limit(value) -> float:
    expected = "a number >= 0 (inf or None for no limit)"
    if value is None:
        return math.inf
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"integrator_limit: got {_show(value)}; expected {expected}") from None
    if math.isnan(x) or x < 0.0:
        raise ValueError(f"integrator_limit: got {_show(value)}; expected {expected}")
    return x


def _gains(name: str, value, n: int) -> list[float]:
    expected = f"a sequence of {n} numbers (" + ", ".join(f"{name}{i + 1}" for i in range(n)) + ")"
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"{name}: got {_show(value)}; expected {expected}")
    if len(value) != n:
        raise ValueError(f"{name}: got {value!r} (length {len(value)}); expected {expected}")
    return [_number(f"{name}{i + 1}", v) for i, v in enumerate(value)]


def _common(row, kp, ki, kd, output_limits, derivative_on, anti_windup, integrator_limit):
    row[KP] = _number("kp", kp)
    row[KI] = _number("ki", ki)
    row[KD] = _number("kd", kd)
    row[UMIN], row[UMAX] = _limits(output_limits)
    row[DERIV] = _option("derivative_on", derivative_on, _DERIV_CODES)
    row[AW] = _option("anti_windup", anti_windup, _AW_CODES)
    row[ILIM] = _integrator_limit(integrator_limit)


def pack_classic(
    kp,
    ki,
    kd,
    *,
    output_limits=(-math.inf, math.inf),
    derivative_on: str = "error",
    anti_windup: str = "none",
    integrator_limit=math.inf,
) -> np.ndarray:
    """Pack a classic PID (paper eq. 24, 26, 28) into a parameter row.

    Parameters
    ----------
    kp, ki, kd : float
        Proportional, integral and derivative gains (finite, ``>= 0``).
    output_limits : tuple of (float or None, float or None), optional
        ``(umin, umax)`` with ``umin < umax``; ``None`` / ``-inf`` / ``inf`` disable a side.
    derivative_on : {"error", "measurement"}, optional
        ``"error"`` uses ``kd*(e(t)-e(t-1))/ts`` (paper); ``"measurement"`` uses
        ``-kd*(y(t)-y(t-1))/ts`` (no derivative kick on set-point steps).
    anti_windup : {"none", "clamp", "conditional"}, optional
        ``"none"`` (paper); ``"clamp"`` keeps ``|ki*e_i| <= integrator_limit``;
        ``"conditional"`` skips the integrator update on a step whose output is at a limit
        while ``e`` pushes further into it.
    integrator_limit : float or None, optional
        Bound of the integral term for ``anti_windup="clamp"`` (``inf``/``None``: no bound).

    Returns
    -------
    numpy.ndarray
        Float64 row of length :data:`NPAR` with ``row[TYPE] == 0.0``.

    Raises
    ------
    ValueError
        One error naming the first invalid parameter, the value given and what was expected.
    """
    row = np.zeros(NPAR)
    row[TYPE] = 0.0
    _common(row, kp, ki, kd, output_limits, derivative_on, anti_windup, integrator_limit)
    return row


def pack_expert(
    kp,
    ki,
    kd,
    M1,
    M2,
    C,
    k,
    eps,
    *,
    resolution: str = "last",
    rule3: str = "printed",
    output_limits=(-math.inf, math.inf),
    derivative_on: str = "error",
    anti_windup: str = "none",
    integrator_limit=math.inf,
) -> np.ndarray:
    """Pack an Expert PID (paper Sec. 3.1, eq. 11-17, Algorithm 1) into a parameter row.

    Parameters
    ----------
    kp, ki, kd : float
        PID gains of the common PID term ``P = kp e + kd de/ts + ki e_i`` (finite, ``>= 0``).
    M1 : float
        Rule-1 threshold (finite, ``> 0``); tiers at ``M1``, ``0.7 M1``, ``0.5 M1``,
        ``0.2 M1``.
    M2 : float
        Strong/weak threshold of rules 2 and 4 (finite, ``>= 0``).
    C : sequence of 4 float
        ``(C1, C2, C3, C4)``, rule-1 tier gains (finite, ``>= 0``).
    k : sequence of 5 float
        ``(k1, k2, k3, k4, k5)``, gains of rules 2 (k1, k2), 4 (k3, k4) and 5 (k5)
        (finite, ``>= 0``). The paper's ordering ``k1 > k3 > k2 > k4 > k5`` is not enforced
        (Tables 2 and 3 satisfy it).
    eps : float
        Rule-5 threshold (finite, ``>= 0``).
    resolution : {"last", "first"}, optional
        ``"last"``: Algorithm 1 as printed, every rule block runs in order 1..5 and the last
        one whose condition holds sets ``u``. ``"first"``: the first rule that holds sets
        ``u`` and later rules are skipped.
    rule3 : {"printed", "grouped"}, optional
        Rule-3 condition ``(e*de<0 and de*de1>0) or e==0`` (``"printed"``) or
        ``e*de<0 and (de*de1>0 or e==0)`` (``"grouped"``).
    output_limits, derivative_on, anti_windup, integrator_limit
        As in :func:`pack_classic`; they act on the PID term / integrator and the final
        output only, never on the rule conditions.

    Returns
    -------
    numpy.ndarray
        Float64 row of length :data:`NPAR` with ``row[TYPE] == 1.0``.

    Raises
    ------
    ValueError
        One error naming the first invalid parameter, the value given and what was expected.
    """
    row = np.zeros(NPAR)
    row[TYPE] = 1.0
    _common(row, kp, ki, kd, output_limits, derivative_on, anti_windup, integrator_limit)
    row[_M1_INDEX] = _number("M1", M1, positive=True)
    row[_M2_INDEX] = _number("M2", M2)
    row[C1 : C4 + 1] = _gains("C", C, 4)
    row[K1 : K5 + 1] = _gains("k", k, 5)
    row[EPS] = _number("eps", eps)
    row[RESOLUTION] = _option("resolution", resolution, _RESOLUTION_CODES)
    row[RULE3] = _option("rule3", rule3, _RULE3_CODES)
    return row


def new_state() -> np.ndarray:
    """Return a fresh state row (``zeros(NST)``): no history, ``e_i = 0``, ``u(t-1) = 0``."""
    return np.zeros(NST)


# The kernels import the layout constants above from this module, so they are imported
# after the constants are defined (the package __init__ always imports this module first).
from .expert import _expert_update  # noqa: E402
from .pid import _pid_update  # noqa: E402


@njit(cache=True)
def axis_update(par, st, e, y, ts):
    """Advance one per-axis controller by one sample and return ``u(t)``.

    Dispatches on ``par[TYPE]``: ``1.0`` runs the Expert PID (Algorithm 1,
    :func:`octopid.control.expert._expert_update`), anything else the classic PID
    (eq. 24, :func:`octopid.control.pid._pid_update`).

    Parameters
    ----------
    par : numpy.ndarray
        Parameter row (length :data:`NPAR`) from :func:`pack_classic` / :func:`pack_expert`.
    st : numpy.ndarray
        State row (length :data:`NST`), updated in place.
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
    if par[TYPE] == 1.0:
        return _expert_update(par, st, e, y, ts)
    return _pid_update(par, st, e, y, ts)
