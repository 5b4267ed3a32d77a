"""Per-flight metrics accumulated inside the kernel, step by step (no logs needed).

A batch of thousands of flights keeps one small accumulator vector per flight instead of
its full logs, so memory stays flat in the number of flights.  The vector is read through
the ``ACC_*`` index constants; :func:`new_accumulator` sets the inputs (the warm-up after
which the tracking error counts, and the hover speed the control effort is measured
from) and :func:`summarize` turns a finished accumulator into named metrics with the
same definitions as :func:`octopid.metrics.compute_metrics` (RMS and max of the 3-D
position error after the warm-up, the share of steps with a rotor at its limit, the
rule shares, thrust and control effort ``sum_k (w_k - w_hover)^2 dt``).

Rule shares.  ``rule{r}_share_{axis}`` (``r`` = 1..5) is the share of the control steps in
which the Expert PID of that axis of the cascade applied rule ``r`` of Algorithm 1 (rule 1
eq. 11 large error, 2 eq. 12-13 error growing, 3 eq. 14 hold, 4 eq. 15-16 error shrinking
with a turn, 5 eq. 17 small error; :func:`octopid.control.expert._expert_rules`), and
``rule_none_share_{axis}`` the share in which no rule fired (``u = u(t-1)``); the six add
up to 1.  They are NaN (not applicable) on an axis flown by a classic PID and for every
axis of a non-cascade controller (SE(3), LQR, PX4, external).  The older ``rule{r}_share``
(deprecated, kept for readers of ``flights.parquet``) pool the six axes of every
controller: a classic axis and a non-cascade controller count in ``rule0_share`` (1/6 per
classic axis of the cascade, 1.0 for SE(3)).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..control.layout import AXIS_NAMES, CTRL_CASCADE, R_X, R_Y, R_Z, RULE, TYPE
from ..flags import Sat

__all__ = ["NACC", "new_accumulator", "summarize", "METRIC_NAMES"]

# inputs
ACC_T_WARMUP = 0  #: s; the tracking error counts from this time on
ACC_HOVER_W = 1  #: rad/s; the control effort is measured from this rotor speed
# accumulated
ACC_N = 2  #: control steps counted after the warm-up
ACC_SUM_E2 = 3  #: sum of the squared 3-D position error after the warm-up, m^2
ACC_MAX_E = 4  #: max 3-D position error after the warm-up, m
ACC_N_ALL = 5  #: every control step
#: min over the flight of cos(phi) cos(theta) (clipped to [-1, 1]); the max tilt angle is its
#: acos, taken once in :func:`summarize` (acos falls as its argument rises)
ACC_MIN_COS_TILT = 6
ACC_ROTOR_SAT = 7  #: steps with a rotor at a speed limit (Sat.ROTOR)
ACC_ANY_SAT = 8  #: steps with any saturation flag
ACC_SUM_THRUST = 9  #: sum of the produced thrust, N
ACC_MAX_THRUST = 10  #: max produced thrust, N
ACC_EFFORT = 11  #: integral of sum_k (w_k - w_hover)^2 dt, rad^2/s
ACC_RULE0 = 12  #: (axis, step) pairs in rule 0 .. 5: ACC_RULE0 + r
N_RULES = 6
N_AXES = len(AXIS_NAMES)
#: control steps in which axis k was flown by an Expert PID: ACC_EXPERT_STEPS + k
ACC_EXPERT_STEPS = ACC_RULE0 + N_RULES
#: control steps in which the Expert PID of axis k applied rule r (0: none):
#: ACC_AXIS_RULE + N_RULES * k + r
ACC_AXIS_RULE = ACC_EXPERT_STEPS + N_AXES
NACC = ACC_AXIS_RULE + N_AXES * N_RULES

_SAT_ROTOR = int(Sat.ROTOR)

#: the names ``summarize`` returns, in order
METRIC_NAMES = ("rms_3d_m", "max_3d_m", "max_tilt_deg", "rotor_sat_share", "any_sat_share",
                "thrust_mean_N", "thrust_max_N", "control_effort_rad2_s",
                *(f"rule{r}_share" for r in range(N_RULES)),
                *(f"rule_none_share_{a}" if r == 0 else f"rule{r}_share_{a}"
                  for a in AXIS_NAMES for r in range(N_RULES)))


def new_accumulator(t_warmup_s: float, hover_speed_rad_s: float) -> np.ndarray:
    """A zeroed accumulator with its two inputs set."""
    acc = np.zeros(NACC)
    acc[ACC_T_WARMUP] = float(t_warmup_s)
    acc[ACC_HOVER_W] = float(hover_speed_rad_s)
    acc[ACC_MAX_E] = 0.0
    acc[ACC_MIN_COS_TILT] = 1.0  # no tilt yet
    return acc


@njit(cache=True, error_model="numpy", inline="always")
def _accumulate(acc, t, ts, s, ref, flags, st, w_cmd, thrust, ctrl_kind, par):
    """Add control step ``t`` (the state and the control computed from it) to ``acc``;
    ``ctrl_kind`` and ``par`` (the bundle's) tell which axes an Expert PID flies."""
    acc[ACC_N_ALL] += 1.0
    c = min(max(math.cos(s[6]) * math.cos(s[7]), -1.0), 1.0)
    if c < acc[ACC_MIN_COS_TILT]:  # the largest tilt so far (its acos: at the end)
        acc[ACC_MIN_COS_TILT] = c
    if flags & _SAT_ROTOR:
        acc[ACC_ROTOR_SAT] += 1.0
    if flags != 0:
        acc[ACC_ANY_SAT] += 1.0
    acc[ACC_SUM_THRUST] += thrust
    if thrust > acc[ACC_MAX_THRUST]:
        acc[ACC_MAX_THRUST] = thrust
    wh = acc[ACC_HOVER_W]
    e2 = 0.0
    for k in range(w_cmd.shape[0]):
        d = w_cmd[k] - wh
        e2 += d * d
    acc[ACC_EFFORT] += e2 * ts
    for j in range(st.shape[0]):
        r = int(st[j, RULE])
        if 0 <= r < N_RULES:
            acc[ACC_RULE0 + r] += 1.0
    if ctrl_kind == CTRL_CASCADE:
        for j in range(min(st.shape[0], par.shape[0], N_AXES)):
            if par[j, TYPE] == 1.0:
                acc[ACC_EXPERT_STEPS + j] += 1.0
                r = int(st[j, RULE])
                if 0 <= r < N_RULES:
                    acc[ACC_AXIS_RULE + N_RULES * j + r] += 1.0
    if t >= acc[ACC_T_WARMUP]:
        dx = s[0] - ref[R_X]
        dy = s[1] - ref[R_Y]
        dz = s[2] - ref[R_Z]
        d2 = dx * dx + dy * dy + dz * dz
        acc[ACC_N] += 1.0
        acc[ACC_SUM_E2] += d2
        d = math.sqrt(d2)
        if d > acc[ACC_MAX_E]:
            acc[ACC_MAX_E] = d


def summarize(acc: np.ndarray) -> dict[str, float]:
    """Named metrics (:data:`METRIC_NAMES`) of a finished accumulator; NaN where undefined
    (no step after the warm-up, or no step at all; for the per-axis rule shares, an axis no
    Expert PID flew)."""
    acc = np.asarray(acc, dtype=float)
    n = acc[ACC_N]
    n_all = acc[ACC_N_ALL]
    nan = math.nan
    n_axes = 6.0
    out = {
        "rms_3d_m": math.sqrt(acc[ACC_SUM_E2] / n) if n > 0 else nan,
        "max_3d_m": acc[ACC_MAX_E] if n > 0 else nan,
        "max_tilt_deg": math.degrees(math.acos(acc[ACC_MIN_COS_TILT])) if n_all > 0 else nan,
        "rotor_sat_share": acc[ACC_ROTOR_SAT] / n_all if n_all > 0 else nan,
        "any_sat_share": acc[ACC_ANY_SAT] / n_all if n_all > 0 else nan,
        "thrust_mean_N": acc[ACC_SUM_THRUST] / n_all if n_all > 0 else nan,
        "thrust_max_N": acc[ACC_MAX_THRUST] if n_all > 0 else nan,
        "control_effort_rad2_s": acc[ACC_EFFORT] if n_all > 0 else nan,
    }
    for r in range(N_RULES):
        out[f"rule{r}_share"] = acc[ACC_RULE0 + r] / (n_all * n_axes) if n_all > 0 else nan
    for k, a in enumerate(AXIS_NAMES):
        n_k = acc[ACC_EXPERT_STEPS + k]
        for r in range(N_RULES):
            name = f"rule_none_share_{a}" if r == 0 else f"rule{r}_share_{a}"
            out[name] = acc[ACC_AXIS_RULE + N_RULES * k + r] / n_k if n_k > 0 else nan
    return out
