"""Classic PID (paper eq. 24, 26, 28), the packed rows and axis_update dispatch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from octopid.control import (
    AW,
    DERIV,
    E1,
    E2,
    EI,
    ILIM,
    KD,
    KI,
    KP,
    NPAR,
    NST,
    NSTEP,
    PID,
    RULE,
    TIER,
    TYPE,
    UMAX,
    UMIN,
    UPREV,
    YPREV,
    axis_update,
    new_state,
    pack_classic,
)

gain = st.floats(0.0, 10.0, allow_nan=False)
sample_time = st.floats(1e-3, 1.0, allow_nan=False)
err = st.floats(-10.0, 10.0, allow_nan=False)


def run(ctrl, es, ys=None):
    if ys is None:
        return [ctrl.update(e) for e in es]
    return [ctrl.update(e, y) for e, y in zip(es, ys, strict=True)]


# ------------------------------------------------------------------ hand-computed sequence
def test_hand_computed_sequence():
    # kp=2, ki=0.5, kd=0.1, ts=0.1
    # step 1: e_i = 0.1, de = 0      -> u = 2*1 + 0 + 0.5*0.1            = 2.05
    # step 2: e_i = 0.4, de = 2      -> u = 2*3 + 0.1*2/0.1 + 0.5*0.4    = 8.2
    # step 3: e_i = 0.2, de = -5     -> u = 2*(-2) + 0.1*(-5)/0.1 + 0.1  = -8.9
    pid = PID(2.0, 0.5, 0.1, 0.1)
    assert run(pid, [1.0, 3.0, -2.0]) == pytest.approx([2.05, 8.2, -8.9], rel=1e-12)
    assert pid.state[EI] == pytest.approx(0.2, rel=1e-12)
    assert pid.state[E1] == -2.0
    assert pid.state[E2] == 3.0
    assert pid.state[NSTEP] == 3.0
    assert pid.state[UPREV] == pytest.approx(-8.9, rel=1e-12)
    assert pid.state[RULE] == 0.0 and pid.state[TIER] == 0.0


def test_first_step_has_no_derivative_kick():
    # de := 0 on the first step: u = kp e + ki e ts only
    pid = PID(1.0, 2.0, 5.0, 0.5)
    assert pid.update(4.0) == pytest.approx(4.0 + 2.0 * 4.0 * 0.5)


def test_integral_includes_current_sample():
    # e_i(t) = e_i(t-1) + e(t) ts is used in the same step (pure I controller)
    pid = PID(0.0, 3.0, 0.0, 0.25)
    assert pid.update(2.0) == pytest.approx(3.0 * 2.0 * 0.25)


# --------------------------------------------------------------------------- closed forms
@settings(max_examples=60, deadline=None)
@given(kp=gain, ki=gain, kd=gain, ts=sample_time, c=err, n=st.integers(1, 40))
def test_constant_error_integral_grows_linearly(kp, ki, kd, ts, c, n):
    pid = PID(kp, ki, kd, ts)
    out = run(pid, [c] * n)
    expected = [kp * c + ki * c * j * ts for j in range(1, n + 1)]
    assert out == pytest.approx(expected, rel=1e-9, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(kp=gain, ki=gain, kd=gain, ts=sample_time, a=err, n=st.integers(2, 30))
def test_ramp_error_closed_form(kp, ki, kd, ts, a, n):
    # e_j = a j: de = a after the first step, e_i = ts a j (j+1)/2
    pid = PID(kp, ki, kd, ts)
    out = run(pid, [a * j for j in range(1, n + 1)])
    expected = [kp * a + ki * ts * a]
    expected += [kp * a * j + kd * a / ts + ki * ts * a * j * (j + 1) / 2 for j in range(2, n + 1)]
    assert out == pytest.approx(expected, rel=1e-9, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    kp=gain, ki=gain, kd=gain, ts=sample_time, es=st.lists(err, min_size=1, max_size=20),
    alpha=st.floats(-3.0, 3.0, allow_nan=False),
)  # fmt: skip
def test_unlimited_pid_is_linear(kp, ki, kd, ts, es, alpha):
    base = run(PID(kp, ki, kd, ts), es)
    scaled = run(PID(kp, ki, kd, ts), [alpha * e for e in es])
    assert scaled == pytest.approx([alpha * u for u in base], rel=1e-9, abs=1e-9)


# -------------------------------------------------------------------- derivative on measurement
def test_derivative_on_measurement_has_no_setpoint_kick():
    # kp=1, kd=0.5, ts=0.1; set point 0 -> 1 at step 2, y = 0, 0, 0.1
    es, ys = [0.0, 1.0, 0.9], [0.0, 0.0, 0.1]
    meas = run(PID(1.0, 0.0, 0.5, 0.1, derivative_on="measurement"), es, ys)
    # step 2: -(0 - 0)/ts = 0 -> u = 1 ; step 3: 0.9 - 0.5*0.1/0.1 = 0.4
    assert meas == pytest.approx([0.0, 1.0, 0.4], rel=1e-12)
    on_error = run(PID(1.0, 0.0, 0.5, 0.1), es)
    # step 2: 1 + 0.5*1/0.1 = 6 ; step 3: 0.9 + 0.5*(-0.1)/0.1 = 0.4
    assert on_error == pytest.approx([0.0, 6.0, 0.4], rel=1e-12)


def test_derivative_on_measurement_first_step_and_state():
    pid = PID(0.0, 0.0, 2.0, 1.0, derivative_on="measurement")
    assert pid.update(1.0, 5.0) == 0.0  # no previous measurement
    assert pid.state[YPREV] == 5.0
    assert pid.update(1.0, 4.0) == pytest.approx(2.0)  # -2*(4-5)/1


def test_derivative_on_measurement_requires_y():
    pid = PID(1.0, 0.0, 1.0, 0.1, derivative_on="measurement")
    with pytest.raises(ValueError, match="y: got None"):
        pid.update(1.0)


# ------------------------------------------------------------------------------ output limits
def test_output_limits_clamp_both_sides():
    pid = PID(1.0, 0.0, 0.0, 1.0, output_limits=(-1.0, 2.0))
    assert run(pid, [5.0, -5.0, 0.5, 2.0, -1.0]) == [2.0, -1.0, 0.5, 2.0, -1.0]
    assert pid.params[UMIN] == -1.0 and pid.params[UMAX] == 2.0


def test_one_sided_limit():
    pid = PID(1.0, 0.0, 0.0, 1.0, output_limits=(None, 2.0))
    assert run(pid, [5.0, -50.0]) == [2.0, -50.0]
    assert pid.params[UMIN] == -math.inf


@settings(max_examples=40, deadline=None)
@given(
    kp=gain, ki=gain, kd=gain, ts=sample_time, es=st.lists(err, min_size=1, max_size=20),
    lo=st.floats(-5.0, 0.0), width=st.floats(0.1, 5.0),
    aw=st.sampled_from(["none", "clamp", "conditional"]),
)  # fmt: skip
def test_output_always_within_limits(kp, ki, kd, ts, es, lo, width, aw):
    pid = PID(kp, ki, kd, ts, output_limits=(lo, lo + width), anti_windup=aw, integrator_limit=1.0)
    assert all(lo <= u <= lo + width for u in run(pid, es))


# ------------------------------------------------------------------------------- anti-windup
def test_anti_windup_clamp():
    # kp=0, ki=2, ts=0.5, |ki e_i| <= 3: e_i = 0.5, 1.0, 1.5, 2.0->1.5, 1.5 ; then e = -1
    pid = PID(0.0, 2.0, 0.0, 0.5, anti_windup="clamp", integrator_limit=3.0)
    assert run(pid, [1.0] * 5) == pytest.approx([1.0, 2.0, 3.0, 3.0, 3.0])
    assert pid.state[EI] == pytest.approx(1.5)
    assert pid.update(-1.0) == pytest.approx(2.0)  # recovers at once: e_i = 1.0
    free = PID(0.0, 2.0, 0.0, 0.5)
    assert run(free, [1.0] * 5 + [-1.0])[-1] == pytest.approx(4.0)  # e_i = 2.0


def test_anti_windup_clamp_negative_side():
    pid = PID(0.0, 2.0, 0.0, 0.5, anti_windup="clamp", integrator_limit=3.0)
    assert run(pid, [-1.0] * 5)[-1] == pytest.approx(-3.0)
    assert pid.state[EI] == pytest.approx(-1.5)


def test_anti_windup_conditional():
    # kp=1, ki=1, ts=1, limits +-2.5, e = 1:
    # step 1: frozen u0 = 1   -> integrate e_i=1, u=2
    # step 2: frozen u0 = 2   -> integrate e_i=2, u=3 -> 2.5
    # step 3,4: frozen u0 = 3 >= 2.5 and e > 0 -> skip, e_i=2, u -> 2.5
    pid = PID(1.0, 1.0, 0.0, 1.0, output_limits=(-2.5, 2.5), anti_windup="conditional")
    assert run(pid, [1.0] * 4) == [2.0, 2.5, 2.5, 2.5]
    assert pid.state[EI] == 2.0
    assert pid.update(-1.0) == 0.0  # e_i = 1, u = -1 + 1
    free = PID(1.0, 1.0, 0.0, 1.0, output_limits=(-2.5, 2.5))
    assert run(free, [1.0] * 4 + [-1.0])[-1] == 2.0  # e_i = 3: still saturated-high side
    low = PID(1.0, 1.0, 0.0, 1.0, output_limits=(-2.5, 2.5), anti_windup="conditional")
    run(low, [-1.0] * 4)
    assert low.state[EI] == -2.0


def test_anti_windup_conditional_integrates_when_error_pulls_back():
    # at the upper limit but e < 0: the integrator update is not skipped
    pid = PID(0.1, 1.0, 0.0, 1.0, output_limits=(-2.5, 2.5), anti_windup="conditional")
    assert run(pid, [1.0] * 4) == pytest.approx([1.1, 2.1, 2.5, 2.5])
    assert pid.state[EI] == 3.0  # step 4 skipped (frozen u0 = 3.1)
    assert pid.update(-0.1) == 2.5  # frozen u0 = 2.99 >= 2.5 but e < 0
    assert pid.state[EI] == pytest.approx(2.9)


# ------------------------------------------------------------------------------------ reset
def test_reset_restores_fresh_behaviour():
    es = [1.0, -2.0, 0.5, 3.0]
    pid = PID(1.5, 0.7, 0.2, 0.05, output_limits=(-4.0, 4.0))
    first = run(pid, es)
    state_ref = pid.state
    pid.reset()
    assert np.all(pid.state == 0.0)
    assert pid.state is state_ref  # in place: views held by others stay valid
    assert run(pid, es) == first


# ------------------------------------------------------------------- packed row and dispatch
def test_pack_classic_layout():
    row = pack_classic(
        1.0, 2.0, 3.0, output_limits=(-4.0, 5.0), derivative_on="measurement",
        anti_windup="clamp", integrator_limit=6.0,
    )  # fmt: skip
    assert row.shape == (NPAR,) and row.dtype == np.float64
    assert (row[TYPE], row[KP], row[KI], row[KD]) == (0.0, 1.0, 2.0, 3.0)
    assert (row[UMIN], row[UMAX], row[DERIV], row[AW], row[ILIM]) == (-4.0, 5.0, 1.0, 1.0, 6.0)
    default = pack_classic(1.0, 0.0, 0.0)
    assert default[UMIN] == -math.inf and default[UMAX] == math.inf
    assert default[DERIV] == 0.0 and default[AW] == 0.0 and default[ILIM] == math.inf
    assert pack_classic(1.0, 0.0, 0.0, anti_windup="conditional")[AW] == 2.0
    st_row = new_state()
    assert st_row.shape == (NST,) and np.all(st_row == 0.0)


def test_axis_update_matches_class():
    es = [0.3, -1.2, 2.0, 2.0, -0.4]
    ys = [1.0, 0.5, -0.2, 0.1, 0.3]
    pid = PID(2.0, 1.0, 0.3, 0.02, output_limits=(-3.0, 3.0), derivative_on="measurement")
    par = pack_classic(2.0, 1.0, 0.3, output_limits=(-3.0, 3.0), derivative_on="measurement")
    sv = new_state()
    got = [axis_update(par, sv, e, y, 0.02) for e, y in zip(es, ys, strict=True)]
    assert got == run(pid, es, ys)
    assert np.array_equal(sv, pid.state)


# ------------------------------------------------------------------------------- validation
BAD_CLASSIC = [
    ("kp", {"kp": -1.0}, "-1.0"),
    ("ki", {"ki": math.nan}, "nan"),
    ("kd", {"kd": math.inf}, "inf"),
    ("kp", {"kp": "fast"}, "'fast'"),
    ("output_limits", {"output_limits": (2.0, 1.0)}, "(2.0, 1.0)"),
    ("output_limits", {"output_limits": (1.0, 1.0)}, "(1.0, 1.0)"),
    ("output_limits", {"output_limits": (math.nan, 1.0)}, "(nan, 1.0)"),
    ("output_limits", {"output_limits": 5.0}, "5.0"),
    ("derivative_on", {"derivative_on": "rate"}, "'rate'"),
    ("anti_windup", {"anti_windup": "backcalc"}, "'backcalc'"),
    ("integrator_limit", {"integrator_limit": -1.0}, "-1.0"),
    ("integrator_limit", {"integrator_limit": math.nan}, "nan"),
]


@pytest.mark.parametrize(("name", "bad", "shown"), BAD_CLASSIC)
def test_pack_classic_validation(name, bad, shown):
    args = {"kp": 1.0, "ki": 0.5, "kd": 0.1}
    kw = {k: v for k, v in bad.items() if k not in args}
    args.update({k: v for k, v in bad.items() if k in args})
    with pytest.raises(ValueError) as exc:
        pack_classic(args["kp"], args["ki"], args["kd"], **kw)
    msg = str(exc.value)
    assert msg.startswith(f"{name}: got {shown}; expected ")


@pytest.mark.parametrize(("name", "bad", "shown"), BAD_CLASSIC)
def test_pid_class_validation(name, bad, shown):
    args = {"kp": 1.0, "ki": 0.5, "kd": 0.1}
    kw = {k: v for k, v in bad.items() if k not in args}
    args.update({k: v for k, v in bad.items() if k in args})
    with pytest.raises(ValueError, match=f"^{name}: got "):
        PID(args["kp"], args["ki"], args["kd"], 0.01, **kw)


def test_validation_message_text():
    with pytest.raises(ValueError) as exc:
        pack_classic(-1.0, 0.0, 0.0)
    assert str(exc.value) == "kp: got -1.0; expected a finite number >= 0"


@pytest.mark.parametrize(("ts", "shown"), [(0.0, "0.0"), (-0.1, "-0.1"), (math.inf, "inf"),
                                           (math.nan, "nan"), ("1ms", "'1ms'")])  # fmt: skip
def test_pid_ts_validation(ts, shown):
    with pytest.raises(ValueError) as exc:
        PID(1.0, 0.0, 0.0, ts)
    assert str(exc.value) == f"ts: got {shown}; expected a finite number > 0"
