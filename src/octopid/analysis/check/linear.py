"""Items 4-5 of ``octopid check``: every loop linearised about hover (python-control).

Linear models (z up, FLU body, small angles, psi = 0; see ``docs/model.md``)
------------------------------------------------------------------------------
* roll / pitch: ``tau -> phi``: ``1 / (J s^2)`` with ``J = 1 / (J^-1)_ii`` (eq. 4, 26);
* yaw: ``1 / (J_zz s^2)``;
* altitude: ``u_z -> z``: ``1 / s^2`` -- with ``F_Tc = m (g + u_z) / (cos phi_d cos theta_d)``
  (eq. 23, z up) ``u_z`` is an acceleration command;
* navigation: ``u_x = theta_d`` is directly an angle in rad (eq. 29) and ``x'' = g theta``;
  ``theta`` follows ``theta_d`` through the closed attitude loop.  The zero-order hold is
  applied to the moment, so the sampled navigation plant ``theta_d -> x`` is the exact ZOH
  discretisation of the cascade ``tau -> (theta, x)`` with the attitude loop closed in
  discrete time.  It refines ``T_att(z) ZOH{g/s^2}``, which would treat ``theta`` as held
  constant between samples (it is not: the moment is held); at small ``ts`` the two agree.
  ``y`` is the mirror image (``y'' = -g
  phi`` and ``phi_d = -u_y``, so the loop is the same with the roll loop inside).  Regime
  pairing (stated in ``data["nav_attitude_regime"]``): the navigation ``base`` regime runs
  with the attitude PID alone (``base``, the classic cascade); rule 5 and every other
  navigation regime with the attitude rule-5 regime (the one that acts near equilibrium;
  the PID itself for a classic attitude loop);
* a first-order motor lag (``motor_time_constant_s > 0``) is added to every plant input;
  with separate spin-up and spin-down constants, their mean (a small oscillation about
  hover spins each rotor up and down in turn); the acceleration limit and the ESC rate and
  resolution are not in the linear model.

Controllers (checked against ``control/pid.py``): ``e_i`` is updated *before* use
(``e_i(t) = e_i(t-1) + e(t) ts``), so ``C(z) = kp + kd (1 - z^-1)/ts + ki ts z / (z - 1)``.
An Expert PID (Sec. 3.1, eq. 11-17) is analysed regime by regime: ``base`` (the PID alone),
rule 1 tier c ``C_c PID`` (eq. 11), rules 2 and 4 strong/weak ``u(t) = u(t-1) + k P(t)``,
i.e. ``k PID / (1 - z^-1)`` (eq. 12, 13, 15, 16), rule 5 ``k5 PID`` (eq. 17).  Rule 3 (eq.
14) holds ``u`` and has no feedback while it acts.  Derivative on measurement gives the same
loop transfer function (it only changes the reference path); output limits and
anti-windup are ignored (linear analysis).

Margins are those of :func:`control.stability_margins`, computed on the exact bilinear image
``z = (1 + w ts/2) / (1 - w ts/2)`` of the discrete loop (the unit circle maps onto the
imaginary axis, so gain and phase margins are unchanged; frequencies are mapped back to
rad/s).  This is python-control's polynomial method on a well-conditioned model; applied to
the z-domain polynomials directly it loses accuracy at small ``ts`` (poles cluster at 1).
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from ...control.lqr import check_findings
from ...control.px4_params import rate_loop_findings
from .table import Finding, _fmt_ts

if TYPE_CHECKING:  # python-control (3 s to import: scipy.signal, matplotlib) is imported
    import control  # by the functions that build or analyse a loop

__all__ = ["NEAR_EQUILIBRIUM", "analyse_loop", "controller_regimes", "double_integrator",
           "pid_controller"]

_STABLE_TOL = 1e-10  # |z| < 1 - tol counts as asymptotically stable

#: the Expert regimes that act near equilibrium: an unstable one is blocking
NEAR_EQUILIBRIUM = ("base", "pid", "rule5")
_LOOPS = ("phi", "theta", "psi", "z", "x", "y")
_LOOP_LABEL = {"phi": "roll", "theta": "pitch", "psi": "yaw", "z": "altitude",
               "x": "navigation x", "y": "navigation y"}


def _db(x: float) -> float:
    if x is None or not math.isfinite(x) or x <= 0.0:
        return math.inf if x is not None and x == math.inf else math.nan
    return 20.0 * math.log10(x)


def _fmt_db(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if math.isinf(x):
        return "inf"
    return f"{x:+.1f} dB"


def _fmt_margins(res) -> str:
    """'GM +52.2/-25.6 dB, PM 26 deg' (gain may grow / shrink by that much)."""
    up, low = res["gm_up_db"], res["gm_low_db"]
    if math.isinf(up) and math.isinf(low):
        gm = "no phase crossover (GM inf)"
    elif math.isinf(low):
        gm = f"GM {_fmt_db(up)}"
    elif math.isinf(up):
        gm = f"GM {_fmt_db(low)} (gain decrease)"
    else:
        gm = f"GM {up:+.1f}/{low:+.1f} dB"
    return f"{gm}, PM {_fmt_deg(res['pm_deg'])}"


def _fmt_rate(x: float) -> str:
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.3g}"


def _fmt_deg(x) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:.0f} deg"


def pid_controller(kp, ki, kd, ts, gain=1.0, incremental=False) -> control.StateSpace:
    """Discrete PID of eq. 24/26/28 (and an Expert regime of it) as a state-space model.

    ``P(z) = kp + kd (1 - z^-1)/ts + ki ts z/(z - 1)`` -- the integral ``e_i(t) = e_i(t-1)
    + e(t) ts`` is updated before use, as in ``control/pid.py`` -- times ``gain``;
    ``incremental=True`` gives ``u(t) = u(t-1) + gain P(t)``, i.e. ``gain P / (1 - z^-1)``
    (Expert rules 2 and 4, eq. 12-16).

    The realisation is minimal (no derivative state when ``kd == 0``, no integral state when
    ``ki == 0``) so that an absent term adds no spurious pole at ``z = 0`` or ``z = 1``.
    States: ``e(t-1)``, ``e_i(t-1)``, ``u(t-1)``.

    Parameters
    ----------
    kp, ki, kd : float
        PID gains.
    ts : float
        Sample time in s.
    gain : float, optional
        Regime gain (``C_c``, ``k_1..k_5``).
    incremental : bool, optional
        Incremental regime ``u(t) = u(t-1) + gain P(t)``.

    Returns
    -------
    control.StateSpace
        Discrete (``dt = ts``), input ``e``, output ``u``.
    """
    import control

    a, b, c = [], [], []
    if kd:
        a.append(0.0)
        b.append(1.0)
        c.append(-kd / ts)
    if ki:
        a.append(1.0)
        b.append(ts)
        c.append(ki)
    n = len(a)
    A = np.diag(a) if n else np.zeros((0, 0))
    B = np.array(b, dtype=float).reshape(n, 1)
    C = gain * np.array(c, dtype=float).reshape(1, n)
    D = np.array([[gain * (kp + kd / ts + ki * ts)]])
    if incremental:
        A2 = np.zeros((n + 1, n + 1))
        A2[:n, :n] = A
        A2[n, :n] = C[0]
        A2[n, n] = 1.0
        A, B, C = A2, np.vstack([B, D]), np.hstack([C, [[1.0]]])
    if A.shape[0] == 0:
        return control.ss([], [], [], D, ts)
    return control.ss(A, B, C, D, ts)


def _continuous_chain(b, lag_s):
    """Continuous ``b / s^2`` (input -> position), optionally behind ``1 / (lag_s s + 1)``."""
    import control

    if lag_s > 0.0:
        A = [[0.0, 1.0, 0.0], [0.0, 0.0, b], [0.0, 0.0, -1.0 / lag_s]]
        return control.ss(A, [[0.0], [0.0], [1.0 / lag_s]], [[1.0, 0.0, 0.0]], [[0.0]])
    return control.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [b]], [[1.0, 0.0]], [[0.0]])


@lru_cache(maxsize=512)
def _zoh_chain(b, lag_s, ts):
    import control

    return control.c2d(_continuous_chain(b, lag_s), ts, "zoh")


def double_integrator(b, ts, lag_s=0.0) -> control.StateSpace:
    """ZOH discretisation of ``b / s^2`` (e.g. ``b = 1/J`` for an attitude axis).

    Parameters
    ----------
    b : float
        Input gain (``1/J`` for a moment input, 1 for the altitude acceleration command).
    ts : float
        Sample time in s.
    lag_s : float, optional
        First-order actuator (motor) time constant; 0 for none.
    """
    return _zoh_chain(float(b), float(lag_s), float(ts))


@lru_cache(maxsize=512)
def _zoh_nav(b_att, g, lag_s, ts):
    """ZOH discretisation of moment -> (attitude angle, position): ``a'' = b tau``,
    ``x'' = g a`` (2 outputs)."""
    import control

    if lag_s > 0.0:
        A = np.zeros((5, 5))
        A[0, 1] = 1.0
        A[1, 4] = b_att
        A[4, 4] = -1.0 / lag_s
        A[2, 3] = 1.0
        A[3, 0] = g
        B = np.zeros((5, 1))
        B[4, 0] = 1.0 / lag_s
    else:
        A = np.zeros((4, 4))
        A[0, 1] = 1.0
        A[2, 3] = 1.0
        A[3, 0] = g
        B = np.zeros((4, 1))
        B[1, 0] = b_att
    C = np.zeros((2, A.shape[0]))
    C[0, 0] = 1.0
    C[1, 2] = 1.0
    return control.c2d(control.ss(A, B, C, np.zeros((2, 1))), ts, "zoh")


def _wplane(L: control.StateSpace) -> control.StateSpace | None:
    """Continuous system ``Lw(w) = L((1 + w T/2) / (1 - w T/2))`` (exact bilinear image)."""
    import control

    T = L.dt
    A, B, C, D = (np.asarray(m, dtype=float) for m in (L.A, L.B, L.C, L.D))
    n = A.shape[0]
    eye = np.eye(n)
    if np.linalg.cond(eye + A) > 1e12:
        return None
    M = np.linalg.inv(eye + A)
    return control.ss((2.0 / T) * M @ (A - eye), M @ B, (4.0 / T) * C @ M, D - C @ M @ B)


def _margins(L: control.StateSpace) -> dict:
    """Gain and phase margins of the discrete loop ``L`` (python-control).

    :func:`control.stability_margins` with ``returnall=True`` gives every crossing; as its
    default does, ``gm_db`` is the gain margin closest to 0 dB and ``pm_deg`` the phase
    margin closest to 0 deg; ``gm_up_db`` / ``gm_low_db`` are the nearest gain margins
    above / below 1 (how much the loop gain may grow / shrink before stability changes).
    """
    import control

    T = L.dt
    out = {"gm_db": math.inf, "gm_up_db": math.inf, "gm_low_db": -math.inf,
           "pm_deg": math.inf, "wpc_rad_s": math.nan, "wgc_rad_s": math.nan}
    Lw = _wplane(L)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            if Lw is not None:
                gms, pms, _sm, wpcs, wgcs, _ws = control.stability_margins(Lw, returnall=True)
                wpcs = (2.0 / T) * np.arctan(np.asarray(wpcs, dtype=float) * T / 2.0)
                wgcs = (2.0 / T) * np.arctan(np.asarray(wgcs, dtype=float) * T / 2.0)
            else:  # pragma: no cover - only for a loop with a pole at z = -1
                gms, pms, _sm, wpcs, wgcs, _ws = control.stability_margins(
                    L, method="frd", returnall=True)
        except Exception:  # noqa: BLE001 - a loop whose margins do not exist
            return out
    gms = np.atleast_1d(np.asarray(gms, dtype=float))
    pms = np.atleast_1d(np.asarray(pms, dtype=float))
    wpcs = np.atleast_1d(wpcs)
    wgcs = np.atleast_1d(wgcs)
    ok = np.isfinite(gms) & (gms > 0.0)
    gms, wpcs = gms[ok], wpcs[ok]
    if gms.size:
        i = int(np.argmin(np.abs(np.log(gms))))
        out["gm_db"] = _db(float(gms[i]))
        out["wpc_rad_s"] = float(wpcs[i])
        if np.any(gms > 1.0):
            out["gm_up_db"] = _db(float(np.min(gms[gms > 1.0])))
        if np.any(gms < 1.0):
            out["gm_low_db"] = _db(float(np.max(gms[gms < 1.0])))
    if pms.size:
        j = int(np.argmin(np.abs(pms)))
        out["pm_deg"] = float(pms[j])
        out["wgc_rad_s"] = float(wgcs[j])
    return out


def analyse_loop(controller: control.StateSpace, plant: control.StateSpace) -> dict:
    """Closed-loop poles and margins of ``controller`` in series with ``plant``, unit
    negative feedback (discrete, same ``dt``).

    Returns
    -------
    dict
        ``stable`` (all poles strictly inside the unit circle), ``max_abs_pole``,
        ``max_re_s`` (largest real part of ``log(z)/ts``, 1/s: the growth rate of the
        least damped mode), ``poles`` (``[re, im]`` pairs), ``gm_db`` (python-control's gain
        margin: the crossing closest to 0 dB; negative when a gain *decrease* by that much
        changes stability), ``gm_up_db`` / ``gm_low_db`` (nearest crossing above / below 1),
        ``pm_deg``, ``wpc_rad_s``, ``wgc_rad_s``.
    """
    import control

    ts = plant.dt
    L = control.series(controller, plant)
    cl = control.feedback(L, 1)
    z = np.linalg.eigvals(np.asarray(cl.A, dtype=float)) if cl.nstates else np.zeros(0)
    mag = np.abs(z)
    max_abs = float(mag.max()) if mag.size else 0.0
    with np.errstate(divide="ignore", invalid="ignore"):  # a pole at z = 0 maps to -inf
        s = np.log(z.astype(complex)) / ts
    max_re = float(np.max(s.real)) if s.size else -math.inf
    res = {
        "stable": bool(max_abs < 1.0 - _STABLE_TOL),
        "max_abs_pole": max_abs,
        "max_re_s": max_re,
        "poles": [[float(p.real), float(p.imag)] for p in sorted(z, key=lambda p: -abs(p))],
    }
    res.update(_margins(L))
    return res


def controller_regimes(spec) -> list[tuple[str, float, bool]]:
    """Linear regimes ``(name, gain, incremental)`` of a gains section (classic or expert).

    A classic PID has the single regime ``pid``.  An Expert PID has ``base`` (the PID
    alone), ``rule1-C1`` .. ``rule1-C4`` (eq. 11), ``rule2-strong`` / ``rule2-weak`` (k1, k2,
    incremental, eq. 12-13), ``rule4-strong`` / ``rule4-weak`` (k3, k4, incremental,
    eq. 15-16) and ``rule5`` (k5, eq. 17).
    """
    if spec.type != "expert":
        return [("pid", 1.0, False)]
    C, k = spec.C, spec.k
    return [
        ("base", 1.0, False),
        *[(f"rule1-C{i + 1}", float(C[i]), False) for i in range(4)],
        ("rule2-strong", float(k[0]), True),
        ("rule2-weak", float(k[1]), True),
        ("rule4-strong", float(k[2]), True),
        ("rule4-weak", float(k[3]), True),
        ("rule5", float(k[4]), False),
    ]


def _near_equilibrium_regime(spec) -> tuple[str, float, bool]:
    """The regime that acts at equilibrium: rule 5 of an Expert PID, else the PID."""
    regs = controller_regimes(spec)
    return regs[-1] if spec.type == "expert" else regs[0]


def _attitude_pairing(att_spec, nav_regime: str) -> tuple[str, float, bool]:
    """Attitude regime inside a navigation regime: ``base`` pairs with the attitude PID
    alone (``base`` / ``pid``, the classic cascade); every other navigation regime with the
    attitude regime that acts near equilibrium (rule 5 of an Expert PID, else the PID)."""
    if nav_regime in ("base", "pid"):
        return controller_regimes(att_spec)[0]
    return _near_equilibrium_regime(att_spec)


@lru_cache(maxsize=4096)
def _analyse_single(pid, regime, b, lag_s, ts):
    kp, ki, kd = pid
    _name, gain, inc = regime
    if gain == 0.0:
        return None
    return analyse_loop(pid_controller(kp, ki, kd, ts, gain, inc), double_integrator(b, ts, lag_s))


@lru_cache(maxsize=4096)
def _analyse_nav(pid, regime, att_pid, att_regime, b_att, g, lag_s, ts):
    import control

    kp, ki, kd = pid
    _name, gain, inc = regime
    if gain == 0.0 or att_regime[1] == 0.0:
        return None
    akp, aki, akd = att_pid
    c_att = pid_controller(akp, aki, akd, ts, att_regime[1], att_regime[2])
    plant = _zoh_nav(b_att, g, lag_s, ts)  # outputs [angle, position]
    inner = control.feedback(control.series(c_att, plant), np.array([[1.0, 0.0]]))
    nav_plant = inner[1, 0]
    return analyse_loop(pid_controller(kp, ki, kd, ts, gain, inc), nav_plant)


def _loop_setup(sc, v):
    """For each loop of vehicle ``v`` (:mod:`~octopid.analysis.check.vehicle`) flown by the model's
    cascade: gains spec, linear plant (input gain ``b``) and its description."""
    af = v.airframe
    E = v.effective  # the identity for the model: its own mixer
    # angular acceleration per commanded moment: J^-1 E_tau (J^-1 for the model)
    Jinv = np.asarray(af.inertia_inv, dtype=float) @ E[1:, 1:]
    J = [1.0 / Jinv[i, i] for i in range(3)]
    lag = 0.5 * (af.motor_time_constant_s + af.motor_time_constant_down)
    g = af.gravity_m_s2
    # u_z -> z'': eq. 23 scales u_z by the model's mass, the vehicle's mass divides (1: model)
    bz = float(E[0, 0]) * v.mixer_airframe.mass_kg / af.mass_kg
    zdesc = ("1/s^2 (u_z is an acceleration)" if bz == 1.0 else
             f"{bz:.4g}/s^2 (u_z is an acceleration of the model: E_00 m_model/m_{v.label})")
    G = sc.gains
    setup = {}
    for loop, b, desc in (("phi", 1.0 / J[0], f"1/({J[0]:.3g} s^2)"),
                          ("theta", 1.0 / J[1], f"1/({J[1]:.3g} s^2)"),
                          ("psi", 1.0 / J[2], f"1/({J[2]:.3g} s^2)"),
                          ("z", bz, zdesc)):
        setup[loop] = {"spec": getattr(G, loop), "kind": "single", "b": b, "plant": desc}
    for loop, att, j in (("x", "theta", J[1]), ("y", "phi", J[0])):
        aspec = getattr(G, att)
        setup[loop] = {
            "spec": getattr(G, loop), "kind": "nav", "att": att, "att_spec": aspec,
            "b_att": 1.0 / j, "g": g, "plant": f"g/s^2 through the closed {att} loop",
        }
    return setup, lag


def _run_regime(entry, regime, lag, ts):
    spec = entry["spec"]
    pid = (float(spec.kp), float(spec.ki), float(spec.kd))
    if entry["kind"] == "single":
        return _analyse_single(pid, regime, entry["b"], lag, ts)
    a = entry["att_spec"]
    apid = (float(a.kp), float(a.ki), float(a.kd))
    areg = _attitude_pairing(a, regime[0])
    return _analyse_nav(pid, regime, apid, areg, entry["b_att"], entry["g"], lag, ts)


def _routh_hint(entry, gain):
    """Continuous limit (ts -> 0, ideal inner loop) of an absolute regime on b/s^2:
    ``s^3 + G b kd s^2 + G b kp s + G b ki`` is stable iff ``G b kp kd > ki``."""
    spec = entry["spec"]
    b = entry["b"] if entry["kind"] == "single" else entry["g"]
    lhs = gain * b * spec.kp * spec.kd
    return lhs, float(spec.ki)


def _describe_pole(res):
    r = res["max_re_s"]
    if not math.isfinite(r) or r == 0.0:  # r == 0: a pole on |z| = 1 to the last bit
        return f"max |z| {res['max_abs_pole']:.5f}"
    if res["stable"]:
        return f"max |z| {res['max_abs_pole']:.5f} (slowest mode {-1.0 / r:.3g} s)"
    return f"max |z| {res['max_abs_pole']:.5f} (errors grow e-fold every {1.0 / r:.3g} s)"


def _linear_findings(setup, lag, data, findings, ts, loops=_LOOPS, tag=""):
    """Item 4: the loops ``loops`` of ``setup`` (:func:`_loop_setup`) at ``ts``; numbers go to
    ``data["linear"]``, ``tag`` ends every topic (`` (plant)``)."""
    lin = {}
    for loop in loops:
        e = setup[loop]
        spec = e["spec"]
        regs: dict[str, dict[str, Any]] = {}
        for reg in controller_regimes(spec):
            res = _run_regime(e, reg, lag, ts)
            regs[reg[0]] = ({"gain": reg[1], "incremental": reg[2], "note": "gain 0: no feedback"}
                            if res is None else {"gain": reg[1], "incremental": reg[2], **res})
        lin[loop] = {
            "controller": spec.type, "kp": spec.kp, "ki": spec.ki, "kd": spec.kd,
            "plant": e["plant"], "regimes": regs,
        }
        if e["kind"] == "nav":
            lin[loop]["attitude_loop"] = e["att"]
            lin[loop]["attitude_regime"] = {
                r: _attitude_pairing(e["att_spec"], r)[0] for r in regs}
            for r in regs:
                regs[r]["attitude_regime"] = lin[loop]["attitude_regime"][r]
        label = _LOOP_LABEL[loop]
        # near-equilibrium regimes: one finding each
        for rname in [r for r in regs if r in NEAR_EQUILIBRIUM]:
            res = regs[rname]
            if "stable" not in res:
                continue
            what = "PID" if rname in ("pid", "base") else f"rule-5 regime (k5 {res['gain']:g})"
            if rname == "base":
                what = "base PID (the PID alone)"
            plant = e["plant"]
            inner_note = ""
            if e["kind"] == "nav":
                areg = _attitude_pairing(e["att_spec"], rname)
                plant += f" ({e['att']} {areg[0]} regime)"
                inner = _run_regime(setup[e["att"]], areg, lag, ts)
                if inner is not None and not inner["stable"]:
                    inner_note = f" (its inner {e['att']} {areg[0]} loop is unstable)"
            head = (f"{loop} ({label}) {what} kp {spec.kp:g} ki {spec.ki:g} kd {spec.kd:g} on "
                    f"{plant} at ts {_fmt_ts(ts)}")
            marg = _fmt_margins(res)
            num = {k: res[k] for k in ("stable", "max_abs_pole", "max_re_s", "gm_db", "gm_up_db",
                                       "gm_low_db", "pm_deg")}
            num.update(loop=loop, regime=rname, ts_s=ts)
            if res["stable"]:
                sev = "ok"
                msg = f"{head}: stable, {_describe_pole(res)}, {marg}"
            else:
                sev = "blocking"
                lhs, ki = _routh_hint(e, res["gain"])
                hint = ""
                if lhs < ki:
                    k = "" if res["gain"] == 1.0 else f"{res['gain']:g} "
                    if e["kind"] == "nav":
                        hint = (f"; even in continuous time with a perfect attitude loop "
                                f"({loop}'' = g u_{loop}) it needs {k}g kp kd > ki: {lhs:.3g} < {ki:g}")
                    else:
                        hint = (f"; even in continuous time it needs {k}kp kd/J > ki: "
                                f"{lhs:.3g} < {ki:g}")
                num.update(routh_lhs=lhs, routh_ki=ki)
                msg = (f"{head}: UNSTABLE{inner_note}, {_describe_pole(res)}, {marg}: near "
                       f"equilibrium this loop diverges{hint}")
            findings.append(Finding(sev, f"linear {loop} {rname}{tag}", msg, num))
        # the other regimes: one summary line
        others = {r: v for r, v in regs.items() if r not in NEAR_EQUILIBRIUM and "stable" in v}
        if others:
            bad = [r for r, v in others.items() if not v["stable"]]
            num = {"unstable": bad, "stable": [r for r in others if r not in bad],
                   "max_abs_pole": {r: v["max_abs_pole"] for r, v in others.items()}, "ts_s": ts}
            if bad:
                worst = max(bad, key=lambda r: others[r]["max_abs_pole"])
                msg = (f"{loop} ({label}) at ts {_fmt_ts(ts)}: regimes {', '.join(bad)} unstable "
                       f"as linear controllers (worst {worst}: {_describe_pole(others[worst])}); "
                       "while one acts the error grows -- a switched controller can be unstable "
                       "even if each regime is stable, and vice versa")
                findings.append(Finding("warning", f"linear {loop} regimes{tag}", msg, num))
            else:
                msg = (f"{loop} ({label}) at ts {_fmt_ts(ts)}: all {len(others)} other Expert "
                       "regimes are stable as linear controllers (switching between them can "
                       "still destabilise)")
                findings.append(Finding("ok", f"linear {loop} regimes{tag}", msg, num))
    data["linear"] = lin
    nav = {loop: {r: f"{setup[loop]['att']}:{a}" for r, a in lin[loop]["attitude_regime"].items()}
           for loop in ("x", "y") if loop in lin}
    if nav:
        data["nav_attitude_regime"] = nav


def _differing_loops(setup, other) -> tuple[str, ...]:
    """The loops whose linear plant in ``setup`` is not the one in ``other``."""
    keys = ("b", "b_att", "g")
    return tuple(loop for loop in _LOOPS
                 if any(setup[loop].get(k) != other[loop].get(k) for k in keys))


def _ts_ranges(entries):
    """'stable for every ts' / 'unstable for every ts' / 'stable up to 5 ms, unstable from 10 ms'."""
    st = [(e["ts"], e["stable"]) for e in entries if e["stable"] is not None]
    if not st:
        return "no feedback", "none"
    ok = [t for t, s in st if s]
    bad = [t for t, s in st if not s]
    if not bad:
        return "stable for every ts", "stable"
    if not ok:
        return "unstable for every ts", "unstable"
    if max(ok) < min(bad):
        return f"stable up to {_fmt_ts(max(ok))}, unstable from {_fmt_ts(min(bad))}", "mixed"
    return (f"stable at {', '.join(_fmt_ts(t) for t in ok)}; unstable at "
            f"{', '.join(_fmt_ts(t) for t in bad)}", "mixed")


def _sweep_findings(sc, data, findings, setup, lag, ts_values, ts_nom):
    sweep: dict[str, dict[str, list[dict]]] = {}
    for loop in _LOOPS:
        e = setup[loop]
        sweep[loop] = {}
        for reg in controller_regimes(e["spec"]):
            rows = []
            for ts in ts_values:
                res = _run_regime(e, reg, lag, ts)
                if res is None:
                    rows.append({"ts": ts, "stable": None, "max_abs_pole": None, "gm_db": None,
                                 "pm_deg": None})
                else:
                    rows.append({"ts": ts, "stable": res["stable"],
                                 "max_abs_pole": res["max_abs_pole"], "gm_db": res["gm_db"],
                                 "pm_deg": res["pm_deg"]})
            sweep[loop][reg[0]] = rows
        parts, sev = [], "ok"
        verdicts = {}
        for rname, rows in sweep[loop].items():
            text, kind = _ts_ranges(rows)
            verdicts[rname] = kind
            if rname in NEAR_EQUILIBRIUM and kind != "stable":
                sev = "warning"
        # group regimes with the same verdict text to keep one line
        groups: dict[str, list[str]] = {}
        for rname, rows in sweep[loop].items():
            groups.setdefault(_ts_ranges(rows)[0], []).append(rname)
        for text, names in groups.items():
            parts.append(f"{' / '.join(names)} {text}")
        gains = {r[0]: r[1] for r in controller_regimes(e["spec"])}
        inc_bad = [r for r in ("rule2-strong", "rule2-weak", "rule4-strong", "rule4-weak")
                   if verdicts.get(r) == "unstable"]
        if inc_bad:
            kname = {"rule2-strong": "k1", "rule2-weak": "k2", "rule4-strong": "k3",
                     "rule4-weak": "k4"}[inc_bad[0]]
            parts.append(
                f"in rules 2/4 u grows by k P each sample, an integrator whose rate {kname}/ts = "
                f"{_fmt_rate(gains[inc_bad[0]] / ts_nom)} 1/s at {_fmt_ts(ts_nom)}")
        lo, hi = min(ts_values), max(ts_values)
        msg = (f"{loop} ({_LOOP_LABEL[loop]}) over ts {_fmt_ts(lo)}..{_fmt_ts(hi)}: "
               + "; ".join(parts))
        findings.append(Finding(sev, f"ts sweep {loop}", msg,
                                {"verdicts": verdicts, "ts_values": list(ts_values)}))
    data["ts_sweep"] = sweep


def _controller_findings(sc, data, findings):
    """Items 4-5 for a controller kind other than the cascade: its closed-loop poles on the
    hover linearisation (``control.lqr.check_findings``; for ``px4`` the rate loop of each
    body axis, ``control.px4_params.rate_loop_findings``); the ``[gains]`` rows are unused."""
    if sc.controller.kind == "px4":
        ctrl = sc.controller.px4_pack(sc.model_airframe, sc.known_failed_rotors)
        rows = rate_loop_findings(ctrl, sc.model_airframe.inertia_kg_m2, float(sc.timing.ts_s))
    else:
        rows = check_findings(sc)
    for sev, topic, msg, num in rows:
        findings.append(Finding(sev, topic, msg, num))
    data["controller"] = {"kind": sc.controller.kind,
                          "closed_loop": [f.numbers for f in findings if f.topic.startswith("linear ")]}
