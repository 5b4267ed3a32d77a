"""Expert PID (paper Sec. 3.1, eq. 11-17, Algorithm 1): rules, boundaries, options, validation.

Unless stated otherwise the controller is a pure P term (kp=1, ki=kd=0, ts=1), so the PID term
P of eq. 11-17 equals e(t) and every expected value below is computed by hand.
Defaults: M1=1, M2=0.5, C=(4, 3, 2, 1.5), k=(5, 2, 3, 0.8, 0.7), eps=0.05.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from octopid.control import (
    C1,
    C4,
    EI,
    EPS,
    K1,
    K5,
    M1,
    M2,
    NPAR,
    PID,
    RESOLUTION,
    RULE,
    RULE3,
    TIER,
    TYPE,
    UPREV,
    ExpertPID,
    axis_update,
    new_state,
    pack_classic,
    pack_expert,
)

C = (4.0, 3.0, 2.0, 1.5)
K = (5.0, 2.0, 3.0, 0.8, 0.7)


def make(**over):
    args = dict(kp=1.0, ki=0.0, kd=0.0, ts=1.0, M1=1.0, M2=0.5, C=C, k=K, eps=0.05)
    opts = {n: over.pop(n) for n in list(over) if n not in args}
    args.update(over)
    return ExpertPID(**args, **opts)


def run(ctrl, es, ys=None):
    """Return [(u, rule, tier)] for the error sequence."""
    out = []
    ys = [None] * len(es) if ys is None else ys
    for e, y in zip(es, ys, strict=True):
        u = ctrl.update(e, y)
        out.append((u, ctrl.rule, ctrl.tier))
    return out


def up(x):
    return float(np.nextafter(x, math.inf))


def down(x):
    return float(np.nextafter(x, -math.inf))


# --------------------------------------------------------------------------------- rule 1
@pytest.mark.parametrize(
    ("e", "u", "tier"),
    [
        (1.2, 4.0 * 1.2, 1),  # |e| > M1
        (-0.8, 3.0 * -0.8, 2),  # |e| > 0.7 M1
        (0.6, 2.0 * 0.6, 3),  # |e| > 0.5 M1
        (-0.3, 1.5 * -0.3, 4),  # |e| > 0.2 M1
    ],
)
def test_rule1_tiers_first_step_first_match(e, u, tier):
    ctrl = make(resolution="first")
    assert run(ctrl, [e]) == [(pytest.approx(u, rel=1e-15), 1, tier)]


@pytest.mark.parametrize(
    ("e2", "u", "rule", "tier"),
    [
        (1.2, 4.0 * 1.2, 1, 1),
        (0.8, 3.0 * 0.8, 1, 2),
        (0.6, 2.0 * 0.6, 1, 3),
        (0.3, 1.5 * 0.3, 1, 4),
        (0.2, 15.0, 0, 0),  # no rule 1 and no other rule: u = u(t-1)
    ],
)
def test_rule1_tiers_under_last(e2, u, rule, tier):
    # step 1: e=3, de=0 -> rule 1 then rule 2 (last wins): u = 0 + k1*3 = 15
    # step 2: e*de < 0, de1 = 0 (second step) -> rules 2-5 do not hold, rule 1 stays
    ctrl = make()
    out = run(ctrl, [3.0, e2])
    assert out[0] == (15.0, 2, 0)
    assert out[1] == (pytest.approx(u, rel=1e-15), rule, tier)


def test_rule1_negative_error_under_last():
    assert run(make(), [-3.0, -0.8])[1] == (pytest.approx(-2.4, rel=1e-15), 1, 2)


def test_rule1_with_full_pid_term():
    # kp=2, ki=0.5, kd=0.1, ts=0.1, M1=1, M2=0.5
    # step 1: e_i=0.3, de=0    P1 = 6 + 0 + 0.15 = 6.15;   rule 2, k1: u1 = 5*6.15 = 30.75
    # step 2: e_i=0.42, de=-1.8 P2 = 2.4 - 1.8 + 0.21 = 0.81; rule 1 tier 1: u2 = 4*0.81 = 3.24
    ctrl = make(kp=2.0, ki=0.5, kd=0.1, ts=0.1)
    out = run(ctrl, [3.0, 1.2])
    assert out[0] == (pytest.approx(30.75, rel=1e-12), 2, 0)
    assert out[1] == (pytest.approx(3.24, rel=1e-12), 1, 1)
    assert ctrl.state[EI] == pytest.approx(0.42, rel=1e-12)


@pytest.mark.parametrize("m1", [1.0, math.pi / 18, 10.0])
@pytest.mark.parametrize(
    ("factor", "tier_at", "tier_above"),
    [(1.0, 2, 1), (0.7, 3, 2), (0.5, 4, 3), (0.2, 0, 4)],
)
def test_rule1_boundaries_are_strict(m1, factor, tier_at, tier_above):
    # |e| = factor*M1 (computed as the kernel does) belongs to the weaker tier
    at = factor * m1
    for e in (at, -at):
        ctrl = make(M1=m1, M2=0.0, eps=0.0, resolution="first")
        u, rule, tier = run(ctrl, [e])[0]
        assert tier == tier_at
        if tier_at == 0:  # no rule 1: rule 2 holds on the first step (de = 0), k1 as M2 = 0
            assert (u, rule) == (pytest.approx(5.0 * e, rel=1e-15), 2)
        else:
            assert (u, rule) == (pytest.approx(C[tier_at - 1] * e, rel=1e-15), 1)
        ctrl = make(M1=m1, M2=0.0, eps=0.0, resolution="first")
        eu = up(at) if e > 0 else -up(at)
        assert run(ctrl, [eu])[0] == (pytest.approx(C[tier_above - 1] * eu, rel=1e-15), 1,
                                      tier_above)  # fmt: skip


# --------------------------------------------------------------------------------- rule 2
def test_rule2_growing_error_strong():
    # M1=100 keeps rule 1 out. step 1: de=0 -> u1 = 0 + 5*1 = 5; step 2: e*de > 0 -> 5 + 5*2
    assert run(make(M1=100.0), [1.0, 2.0]) == [(5.0, 2, 0), (15.0, 2, 0)]
    assert run(make(M1=100.0), [-1.0, -2.0]) == [(-5.0, 2, 0), (-15.0, 2, 0)]


def test_rule2_growing_error_weak():
    # |e| < M2: k2 = 2. u1 = 2*0.125 = 0.25; u2 = 0.25 + 2*0.25 = 0.75
    assert run(make(M1=100.0), [0.125, 0.25]) == [(0.25, 2, 0), (0.75, 2, 0)]


def test_rule2_constant_error_de_zero():
    # de == 0 -> rule 2: u2 = 5 + 5*1 = 10, u3 = 15
    assert [u for u, *_ in run(make(M1=100.0), [1.0, 1.0, 1.0])] == [5.0, 10.0, 15.0]
    assert make(M1=100.0).update(1.0) == 5.0


def test_rule2_boundary_at_m2():
    # |e| = M2 uses the strong gain k1; just below uses k2
    assert run(make(M1=100.0), [0.5, 0.5]) == [(2.5, 2, 0), (5.0, 2, 0)]
    e = down(0.5)
    assert run(make(M1=100.0), [e])[0] == (pytest.approx(2.0 * e, rel=1e-15), 2, 0)
    assert run(make(M1=100.0), [-0.5])[0] == (-2.5, 2, 0)


# --------------------------------------------------------------------------------- rule 3
def test_rule3_holds_previous_output():
    # step 1: rule 2 -> 5 ; step 2: e*de<0, de1=0 -> no rule -> 5 ;
    # step 3: e*de<0 and de*de1>0 -> rule 3 holds u(t-1) = 5
    out = run(make(M1=100.0), [1.0, 0.75, 0.5])
    assert out == [(5.0, 2, 0), (5.0, 0, 0), (5.0, 3, 0)]


def test_rule3_holds_rule1_value_under_last():
    # M1 = 2: tier 4 for 0.4 < |e| <= 1.0
    # step 1: rule 1 (1.5*1) then rule 2 -> 5
    # step 2: rule 1 tier 4: 1.5*0.75 = 1.125 (nothing else holds)
    # step 3: rule 1 tier 4: 1.5*0.5 = 0.75, then rule 3 holds THAT value (not u(t-1) = 1.125)
    out = run(make(M1=2.0), [1.0, 0.75, 0.5])
    assert out == [(5.0, 2, 0), (1.125, 1, 4), (0.75, 3, 0)]
    # under "first", rule 1 acts and rule 3 is skipped: same value, rule 1
    out = run(make(M1=2.0, resolution="first"), [1.0, 0.75, 0.5])
    assert out == [(1.5, 1, 4), (1.125, 1, 4), (0.75, 1, 4)]


def test_rule3_zero_error_printed_vs_grouped_under_first():
    # kd = 0.1: step 1 P = 1 (de=0) -> rule 2, u1 = 5
    # step 2: e=0, de=-1, P = 0.1*(-1)/1 = -0.1; rules 1, 2 do not hold
    #   printed: "... or e == 0" -> rule 3 holds u(t-1) = 5
    #   grouped: e*de = 0, so rule 3 and 4 do not hold -> rule 5 (|0| <= eps): 0.7*(-0.1)
    printed = run(make(M1=100.0, kd=0.1, resolution="first"), [1.0, 0.0])
    grouped = run(make(M1=100.0, kd=0.1, resolution="first", rule3="grouped"), [1.0, 0.0])
    assert printed == [(5.0, 2, 0), (5.0, 3, 0)]
    assert grouped == [(5.0, 2, 0), (pytest.approx(-0.07, rel=1e-12), 5, 0)]


def test_rule3_zero_error_under_last_rule5_wins():
    for rule3 in ("printed", "grouped"):
        out = run(make(M1=100.0, kd=0.1, rule3=rule3), [1.0, 0.0])
        assert out[1] == (pytest.approx(-0.07, rel=1e-12), 5, 0)


def test_rule3_grouped_same_as_printed_for_nonzero_error():
    seq = [1.0, 0.75, 0.5, 0.25]
    assert run(make(M1=100.0, rule3="grouped"), seq) == run(make(M1=100.0), seq)
    assert run(make(M1=100.0, rule3="grouped"), seq)[2] == (5.0, 3, 0)


# --------------------------------------------------------------------------------- rule 4
def test_rule4_extremum_strong():
    # u1 = 5 ; u2 = 5 + 5*2 = 15 ; step 3: e*de<0, de*de1<0, |e|>=M2 -> 15 + 3*1.5 = 19.5
    assert run(make(M1=100.0), [1.0, 2.0, 1.5])[2] == (19.5, 4, 0)
    assert run(make(M1=100.0), [-1.0, -2.0, -1.5])[2] == (-19.5, 4, 0)


def test_rule4_extremum_weak():
    # u1 = 2*0.25 = 0.5 ; u2 = 0.5 + 5*0.5 = 3 ; step 3 |e| < M2 -> 3 + 0.8*0.375 = 3.3
    out = run(make(M1=100.0), [0.25, 0.5, 0.375])
    assert out[:2] == [(0.5, 2, 0), (3.0, 2, 0)]
    assert out[2] == (pytest.approx(3.3, rel=1e-15), 4, 0)


def test_rule4_boundary_at_m2():
    # u2 = 15; e3 = M2 -> k3: 15 + 3*0.5 = 16.5 ; just below -> k4
    assert run(make(M1=100.0), [1.0, 2.0, 0.5])[2] == (16.5, 4, 0)
    e = down(0.5)
    assert run(make(M1=100.0), [1.0, 2.0, e])[2] == (pytest.approx(15.0 + 0.8 * e), 4, 0)


# --------------------------------------------------------------------------------- rule 5
def test_rule5_boundary_at_eps():
    # |e| = eps -> rule 5 overrides rule 2 (first step): 0.7*0.05 ; just above -> rule 2, k2
    assert run(make(), [0.05]) == [(pytest.approx(0.035, rel=1e-15), 5, 0)]
    assert run(make(), [-0.05]) == [(pytest.approx(-0.035, rel=1e-15), 5, 0)]
    e = up(0.05)
    assert run(make(), [e]) == [(pytest.approx(2.0 * e, rel=1e-15), 2, 0)]


def test_rule5_overrides_rules_2_and_4_under_last_only():
    # eps = 0.5, M2 = 0.25, M1 = 100: every |e| <= eps
    seq = [0.25, 0.5, 0.375]
    last = run(make(M1=100.0, M2=0.25, eps=0.5), seq)
    assert last == [(0.175, 5, 0), (0.35, 5, 0), (pytest.approx(0.2625, rel=1e-15), 5, 0)]
    # first: rule 2 (k1): 1.25 ; rule 2: 1.25 + 5*0.5 = 3.75 ; rule 4 (k3): 3.75 + 3*0.375
    first = run(make(M1=100.0, M2=0.25, eps=0.5, resolution="first"), seq)
    assert first == [(1.25, 2, 0), (3.75, 2, 0), (4.875, 4, 0)]


def test_rule5_under_first_when_rules_2_to_4_do_not_hold():
    # step 2: e*de < 0, de1 = 0 -> rules 2-4 do not hold, rule 5: 0.7*0.25
    out = run(make(M1=100.0, M2=0.25, eps=0.5, resolution="first"), [0.5, 0.25])
    assert out[1] == (0.175, 5, 0)


# ------------------------------------------------------------------------- rule ordering
def test_rules_1_and_2_both_hold_resolution():
    # first step, |e| = 3 > M1: rule 1 (C1) and rule 2 (de = 0, k1) both hold
    assert run(make(), [3.0]) == [(15.0, 2, 0)]
    assert run(make(resolution="first"), [3.0]) == [(12.0, 1, 1)]


def test_paper_table2_roll_gains_first_step():
    # Table 2 roll: kp=80, kd=4, ki=20, M1=pi/18, M2=pi/180, C=(120,100,80,60),
    # k=(50,10,30,8,7), eps=pi/600; ts = 0.01 (not given by the paper)
    # e = 0.2 rad: P = 80*0.2 + 0 + 20*0.2*0.01 = 16.04
    args = dict(
        kp=80.0, ki=20.0, kd=4.0, ts=0.01, M1=math.pi / 18, M2=math.pi / 180,
        C=(120.0, 100.0, 80.0, 60.0), k=(50.0, 10.0, 30.0, 8.0, 7.0), eps=math.pi / 600,
    )  # fmt: skip
    assert run(ExpertPID(**args), [0.2]) == [(pytest.approx(50 * 16.04, rel=1e-12), 2, 0)]
    first = ExpertPID(**args, resolution="first")
    assert run(first, [0.2]) == [(pytest.approx(120 * 16.04, rel=1e-12), 1, 1)]


# --------------------------------------------------------------- first and second step
def test_first_step_derivative_is_zero():
    # kd = 10 would add 10*e/ts if de were e - 0 on the first step
    assert make(kd=10.0, M1=100.0).update(1.0) == 5.0


def test_second_step_de1_is_zero():
    # step 2: de = -1, e*de < 0. With de1 := 0 neither rule 3 nor rule 4 holds -> u = u(t-1).
    # (Taking e(t-2) = 0 would give de1 = 2, de*de1 < 0 and rule 4.)
    out = run(make(M1=100.0), [2.0, 1.0])
    assert out == [(10.0, 2, 0), (10.0, 0, 0)]
    # from the third step on, de1 is the real difference: rule 4
    # u1 = 5, u2 = 5 + 5*2 = 15, step 3: de = -1, de1 = 1 -> 15 + 3*1
    assert run(make(M1=100.0), [1.0, 2.0, 1.0])[2] == (18.0, 4, 0)


def test_sign_conditions_do_not_underflow():
    # e*de = 2e-400 underflows to 0 in float64; the rules use signs, so rule 2 still holds:
    # u1 = 2*1e-200, u2 = u1 + 2*2e-200
    out = run(make(M1=1.0, eps=0.0), [1e-200, 2e-200])
    assert out[1] == (pytest.approx(6e-200, rel=1e-12), 2, 0)


def test_uncovered_case_keeps_previous_output():
    # e*de < 0 after a step with de = 0: de*de1 = 0, no rule -> u(t-1)
    assert run(make(M1=100.0), [1.0, 1.0, 0.75])[2] == (10.0, 0, 0)


# ------------------------------------------------------------- limits and PID-term options
def test_output_limits_store_clamped_value():
    # u2 = 5 + 10 = 15 -> 10 (stored); step 3: e*de>0 with e<0, |e|<M2 -> 10 + 2*(-0.25)
    ctrl = make(M1=100.0, output_limits=(-10.0, 10.0))
    assert [u for u, *_ in run(ctrl, [1.0, 2.0, -0.25])] == [5.0, 10.0, 9.5]
    assert ctrl.state[UPREV] == 9.5


def test_anti_windup_clamp_expert():
    # kp=0, ki=1, |ki e_i| <= 2: P = 1, 2, 2 -> u = 5, 15, 25 (30 without the clamp)
    ctrl = make(kp=0.0, ki=1.0, M1=100.0, eps=0.0, anti_windup="clamp", integrator_limit=2.0)
    assert [u for u, *_ in run(ctrl, [1.0, 1.0, 1.0])] == [5.0, 15.0, 25.0]
    assert ctrl.state[EI] == 2.0
    assert [u for u, *_ in run(make(kp=0.0, ki=1.0, M1=100.0), [1.0] * 3)] == [5.0, 15.0, 30.0]


def test_anti_windup_conditional_expert():
    # kp=0, ki=1, limits +-20, rule 2 (k1=5) each step:
    # step 1: frozen u0 = 0 + 5*0 = 0   -> integrate: e_i=1, u=5
    # step 2: frozen u0 = 5 + 5*1 = 10  -> integrate: e_i=2, u=15
    # step 3: frozen u0 = 15 + 10 = 25 >= 20 and e > 0 -> skip: e_i=2, u=20
    # step 4: frozen u0 = 20 + 10 = 30  -> skip
    kw = dict(kp=0.0, ki=1.0, M1=100.0, eps=0.0, output_limits=(-20.0, 20.0))
    ctrl = make(**kw, anti_windup="conditional")
    assert [u for u, *_ in run(ctrl, [1.0] * 4)] == [5.0, 15.0, 20.0, 20.0]
    assert ctrl.state[EI] == 2.0
    free = make(**kw)
    run(free, [1.0] * 4)
    assert free.state[EI] == 4.0
    # limits +-12: step 2 integrates although the result (15) is beyond the limit, because
    # the frozen output u0 = 10 is not at the limit; step 3 (u0 = 12 + 10) skips
    kw["output_limits"] = (-12.0, 12.0)
    ctrl = make(**kw, anti_windup="conditional")
    assert [u for u, *_ in run(ctrl, [1.0] * 2)] == [5.0, 12.0]
    assert ctrl.state[EI] == 2.0
    assert ctrl.update(1.0) == 12.0 and ctrl.state[EI] == 2.0


def test_derivative_on_measurement_expert():
    # kp=0, kd=1, ts=1: rules use de of the error, P uses -(y - y_prev)
    # step 1: P=0, rule 2 -> 0 ; step 2: e grows (set point), y const: P=0, rule 2 -> 0
    # step 3: de = 0 -> rule 2, y 0 -> 0.5: P = -0.5 -> 0 + 5*(-0.5) = -2.5
    ctrl = make(kp=0.0, kd=1.0, M1=100.0, derivative_on="measurement")
    assert run(ctrl, [1.0, 2.0, 2.0], [0.0, 0.0, 0.5]) == [(0.0, 2, 0), (0.0, 2, 0),
                                                            (-2.5, 2, 0)]  # fmt: skip
    # derivative on the error: step 2 P = 1 -> 5 ; step 3 P = 0 -> 5
    assert [u for u, *_ in run(make(kp=0.0, kd=1.0, M1=100.0), [1.0, 2.0, 2.0])] == [0.0, 5.0, 5.0]
    with pytest.raises(ValueError, match="y: got None"):
        make(derivative_on="measurement").update(1.0)


def test_reset():
    seq = [3.0, 1.2, 0.8, 0.8, -0.1]
    ctrl = make(output_limits=(-10.0, 10.0))
    ref = run(ctrl, seq)
    assert ctrl.state[UPREV] != 0.0
    ctrl.reset()
    assert np.all(ctrl.state == 0.0) and ctrl.rule == 0 and ctrl.tier == 0
    assert run(ctrl, seq) == ref


# ---------------------------------------------------------------- packed row and dispatch
def test_pack_expert_layout():
    row = pack_expert(1.0, 2.0, 3.0, 0.5, 0.25, C, K, 0.01, resolution="first", rule3="grouped")
    assert row.shape == (NPAR,)
    assert row[TYPE] == 1.0 and row[M1] == 0.5 and row[M2] == 0.25 and row[EPS] == 0.01
    assert list(row[C1 : C4 + 1]) == list(C) and list(row[K1 : K5 + 1]) == list(K)
    assert row[RESOLUTION] == 1.0 and row[RULE3] == 1.0 and row[23] == 0.0
    row = pack_expert(1.0, 2.0, 3.0, 0.5, 0.25, np.array(C), list(K), 0.01)
    assert row[RESOLUTION] == 0.0 and row[RULE3] == 0.0


def test_pack_expert_does_not_enforce_gain_ordering():
    # k1 > k3 > k2 > k4 > k5 is the paper's design rule, not a constraint
    row = pack_expert(1.0, 0.0, 0.0, 1.0, 0.5, (1.0, 2.0, 3.0, 4.0), (1.0, 2.0, 3.0, 4.0, 5.0), 0)
    assert list(row[K1 : K5 + 1]) == [1.0, 2.0, 3.0, 4.0, 5.0]


def test_axis_update_dispatches_to_expert():
    seq = [3.0, 1.2, 0.8, 0.8, 0.9, -0.02, 0.0]
    ctrl = make(kp=2.0, ki=0.5, kd=0.1, ts=0.1)
    par = pack_expert(2.0, 0.5, 0.1, 1.0, 0.5, C, K, 0.05)
    sv = new_state()
    got = [axis_update(par, sv, e, math.nan, 0.1) for e in seq]
    assert got == [u for u, *_ in run(ctrl, seq)]
    assert np.array_equal(sv, ctrl.state, equal_nan=True)
    # the same errors through a classic row give the plain PID output
    pid = PID(2.0, 0.5, 0.1, 0.1)
    sc = new_state()
    prow = pack_classic(2.0, 0.5, 0.1)
    classic = [axis_update(prow, sc, e, math.nan, 0.1) for e in seq]
    assert classic == [pid.update(e) for e in seq]
    assert classic != got
    assert sc[RULE] == 0.0 and sc[TIER] == 0.0


# ------------------------------------------------------------------------------ validation
BAD_EXPERT = [
    ("kp", {"kp": -1.0}, "-1.0"),
    ("kd", {"kd": math.nan}, "nan"),
    ("M1", {"M1": 0.0}, "0.0"),
    ("M1", {"M1": -1.0}, "-1.0"),
    ("M1", {"M1": math.inf}, "inf"),
    ("M2", {"M2": -0.1}, "-0.1"),
    ("eps", {"eps": -0.01}, "-0.01"),
    ("C", {"C": (1.0, 2.0, 3.0)}, "(1.0, 2.0, 3.0) (length 3)"),
    ("C", {"C": 5.0}, "5.0"),
    ("k", {"k": (1.0, 2.0, 3.0, 4.0)}, "(1.0, 2.0, 3.0, 4.0) (length 4)"),
    ("C2", {"C": (1.0, -2.0, 3.0, 4.0)}, "-2.0"),
    ("k5", {"k": (1.0, 2.0, 3.0, 4.0, math.nan)}, "nan"),
    ("k1", {"k": (-5.0, 2.0, 3.0, 4.0, 5.0)}, "-5.0"),
    ("resolution", {"resolution": "middle"}, "'middle'"),
    ("rule3", {"rule3": "other"}, "'other'"),
    ("output_limits", {"output_limits": (3.0, -3.0)}, "(3.0, -3.0)"),
    ("anti_windup", {"anti_windup": "on"}, "'on'"),
    ("derivative_on", {"derivative_on": "y"}, "'y'"),
    ("integrator_limit", {"integrator_limit": -2.0}, "-2.0"),
]

POSITIONAL = ("kp", "ki", "kd", "M1", "M2", "C", "k", "eps")


@pytest.mark.parametrize(("name", "bad", "shown"), BAD_EXPERT)
def test_pack_expert_validation(name, bad, shown):
    args = dict(kp=1.0, ki=0.5, kd=0.1, M1=1.0, M2=0.5, C=C, k=K, eps=0.05)
    args.update({n: v for n, v in bad.items() if n in POSITIONAL})
    kw = {n: v for n, v in bad.items() if n not in POSITIONAL}
    with pytest.raises(ValueError) as exc:
        pack_expert(*(args[n] for n in POSITIONAL), **kw)
    assert str(exc.value).startswith(f"{name}: got {shown}; expected ")


@pytest.mark.parametrize(("name", "bad", "shown"), BAD_EXPERT)
def test_expert_class_validation(name, bad, shown):
    with pytest.raises(ValueError) as exc:
        make(**bad)
    assert str(exc.value).startswith(f"{name}: got {shown}; expected ")


def test_expert_validation_messages_text():
    with pytest.raises(ValueError) as exc:
        make(M1=0.0)
    assert str(exc.value) == "M1: got 0.0; expected a finite number > 0"
    with pytest.raises(ValueError) as exc:
        make(C=(1.0, 2.0))
    assert str(exc.value) == (
        "C: got (1.0, 2.0) (length 2); expected a sequence of 4 numbers (C1, C2, C3, C4)"
    )
    with pytest.raises(ValueError) as exc:
        make(resolution="middle")
    assert str(exc.value) == "resolution: got 'middle'; expected one of 'last', 'first'"
    with pytest.raises(ValueError, match=r"^ts: got 0\.0; expected a finite number > 0$"):
        make(ts=0.0)


# ---------------------------------------------------------------------------- properties
gain = st.floats(0.0, 10.0, allow_nan=False)
sample_time = st.floats(1e-3, 1.0, allow_nan=False)
# a small value set makes de == 0, e == 0 and sign changes frequent
err_values = st.one_of(
    st.sampled_from([-2.0, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 2.0]),
    st.floats(-3.0, 3.0, allow_nan=False),
)
err_seq = st.lists(err_values, min_size=1, max_size=25)
c_gains = st.tuples(*[st.floats(0.0, 50.0, allow_nan=False)] * 4)
k_gains = st.tuples(*[st.floats(0.0, 50.0, allow_nan=False)] * 5)


@settings(max_examples=60, deadline=None)
@given(
    kp=gain, ki=gain, kd=gain, ts=sample_time, m1=st.floats(0.01, 10.0),
    m2=st.floats(0.0, 5.0), k=k_gains, eps=st.floats(0.01, 2.0),
    fr=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=25),
)  # fmt: skip
def test_small_error_always_rule5_equals_k5_times_pid(kp, ki, kd, ts, m1, m2, k, eps, fr):
    # |e| <= eps at every step: under "last" rule 5 acts every step, u = k5 * P = k5 * PID(e)
    es = [f * eps for f in fr]
    ctrl = ExpertPID(kp, ki, kd, ts, m1, m2, C, k, eps)
    pid = PID(kp, ki, kd, ts)
    for e in es:
        u = ctrl.update(e)
        assert ctrl.rule == 5
        assert u == pytest.approx(k[4] * pid.update(e), rel=1e-12, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    kp=gain, ki=gain, kd=gain, ts=sample_time, m1=st.floats(0.01, 10.0), c=c_gains,
    fr=st.lists(st.tuples(st.sampled_from([-1.0, 1.0]), st.floats(0.21, 5.0)), min_size=1,
                max_size=25),
)  # fmt: skip
def test_large_error_first_match_is_scaled_pid(kp, ki, kd, ts, m1, c, fr):
    # |e| > 0.2 M1 every step: under "first" rule 1 acts every step, u = C_tier * PID(e);
    # with C = (1, 1, 1, 1) the Expert PID reproduces the classic PID exactly
    es = [s * f * m1 for s, f in fr]
    ctrl = ExpertPID(kp, ki, kd, ts, m1, 0.5, c, K, 0.0, resolution="first")
    ones = ExpertPID(kp, ki, kd, ts, m1, 0.5, (1, 1, 1, 1), K, 0.0, resolution="first")
    pid = PID(kp, ki, kd, ts)
    for e in es:
        u = ctrl.update(e)
        ae = abs(e)
        tier = 1 if ae > m1 else 2 if ae > 0.7 * m1 else 3 if ae > 0.5 * m1 else 4
        assert (ctrl.rule, ctrl.tier) == (1, tier)
        p = pid.update(e)
        assert u == pytest.approx(c[tier - 1] * p, rel=1e-12, abs=1e-12)
        assert ones.update(e) == p


@settings(max_examples=80, deadline=None)
@given(
    kp=gain, ki=gain, kd=gain, ts=sample_time, m1=st.floats(0.01, 10.0),
    m2=st.floats(0.0, 3.0), c=c_gains, k=k_gains, eps=st.floats(0.0, 1.0), es=err_seq,
)  # fmt: skip
def test_rule3_option_has_no_effect_under_last(kp, ki, kd, ts, m1, m2, c, k, eps, es):
    # the readings differ only at e == 0, where rule 5 (eps >= 0) always overrides under "last"
    a = ExpertPID(kp, ki, kd, ts, m1, m2, c, k, eps, rule3="printed")
    b = ExpertPID(kp, ki, kd, ts, m1, m2, c, k, eps, rule3="grouped")
    assert run(a, es) == run(b, es)


@settings(max_examples=80, deadline=None)
@given(
    kp=gain, ki=gain, kd=gain, ts=sample_time, m1=st.floats(0.01, 10.0),
    m2=st.floats(0.0, 3.0), c=c_gains, k=k_gains, eps=st.floats(0.0, 1.0), es=err_seq,
    resolution=st.sampled_from(["last", "first"]), rule3=st.sampled_from(["printed", "grouped"]),
    lim=st.floats(0.5, 100.0),
)  # fmt: skip
def test_rule_diagnostics_are_consistent(
    kp, ki, kd, ts, m1, m2, c, k, eps, es, resolution, rule3, lim
):
    ctrl = ExpertPID(kp, ki, kd, ts, m1, m2, c, k, eps, resolution=resolution, rule3=rule3,
                     output_limits=(-lim, lim))  # fmt: skip
    uprev = 0.0
    for e in es:
        u = ctrl.update(e)
        assert -lim <= u <= lim
        assert (ctrl.tier != 0) == (ctrl.rule == 1)
        ae = abs(e)
        if ctrl.rule == 1:
            tier = 1 if ae > m1 else 2 if ae > 0.7 * m1 else 3 if ae > 0.5 * m1 else 4
            assert ctrl.tier == tier
        if ctrl.rule == 0:
            assert u == uprev
        if resolution == "last" and ae <= eps:
            assert ctrl.rule == 5
        if resolution == "first":
            if ae > 0.2 * m1:
                assert ctrl.rule == 1
            if ctrl.rule == 3:
                assert u == uprev
        assert ctrl.state[UPREV] == u
        uprev = u
