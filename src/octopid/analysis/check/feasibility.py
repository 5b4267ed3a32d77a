"""Items 1-3 of ``octopid check``: thrust, moments around hover and tilt authority.

* **Thrust** (eq. 8, 25): the rotor-limited total thrust ``n c_T w_max^2`` and the
  thrust-to-weight ratio against ``F_Tmax`` of Table 4, the hover rotor speed and the
  thrust headroom.
* **Moments around hover** (eq. 18, 22, 27): the largest roll, pitch and yaw moment the
  rotors can produce while they hold the hover thrust and keep the two other moments at
  zero -- a linear program over ``U = w^2`` in ``[w_min^2, w_max^2]`` (scipy's HiGHS) --
  against the moment saturations ``u_phi``, ``u_theta``, ``u_psi`` of Table 4.
* **Tilt** (eq. 23, 29): the tilt at which the rotors can still hold altitude,
  ``acos(m g / T_max)``, against the ``phi_d`` / ``theta_d`` saturation, and ``F_Tc`` at
  the combined worst tilt.

Each item is computed for one :class:`~octopid.analysis.check.vehicle.Vehicle`: the model (its
own mixer) or the plant under the model's mixer, whose hover is the wrench the trimmed
loops command.

Forces in N, moments in N m, rotor speeds in rad/s inside (RPM only in the messages).
"""

from __future__ import annotations

import math

import numpy as np

from ...vehicle.airframe import RPM_TO_RAD_S
from ...vehicle.allocation import allocate_detailed, mixer_matrix
from .table import Finding

__all__ = ["HEADROOM_WARN", "TILT_MARGIN_WARN", "hover_moment_capability"]

#: thresholds of the warnings
HEADROOM_WARN = 0.30  # thrust headroom above hover, fraction of the weight (T/W < 1.3)
TILT_MARGIN_WARN = 0.20  # thrust left at the worst tilt, fraction of F_Tc there


def _rpm(w_rad_s: float) -> float:
    return w_rad_s / RPM_TO_RAD_S


def _rotor_bounds(af, failed):
    lo, hi = af.speed_min_rad_s**2, af.speed_max_rad_s**2
    return [(0.0, 0.0) if k in failed else (lo / hi, 1.0) for k in range(af.n_rotors)], hi


def _lp_extreme(C, row, sign, fixed_rows, fixed_vals, bounds, scale):
    """max sign * (C[row] U) s.t. C[fixed_rows] U = fixed_vals, U/scale in bounds."""
    from scipy.optimize import linprog

    Cs = C * scale
    res = linprog(-sign * Cs[row], A_eq=Cs[fixed_rows], b_eq=fixed_vals, bounds=bounds,
                  method="highs")
    if res.status != 0:
        return None, None
    return float(sign * (Cs[row] @ res.x)), res.x * scale


def hover_moment_capability(airframe, failed=()) -> dict[str, tuple[float, float]]:
    """The largest negative and positive roll, pitch and yaw moments (N m) the rotors can
    make while holding hover thrust with the other two moments zero (linear programs over
    U = w^2 in the rotor limits).  ``failed``: 0-based failed rotors."""
    bounds, umax = _rotor_bounds(airframe, failed)
    C = np.asarray(airframe.effectiveness, dtype=float)
    out = {}
    for name, row in (("roll", 1), ("pitch", 2), ("yaw", 3)):
        fixed = [0, *[r for r in (1, 2, 3) if r != row]]
        vals = [airframe.weight_N, 0.0, 0.0]
        pos, _ = _lp_extreme(C, row, 1.0, fixed, vals, bounds, umax)
        neg, _ = _lp_extreme(C, row, -1.0, fixed, vals, bounds, umax)
        out[name] = (-neg if neg is not None else 0.0, pos if pos is not None else 0.0)
    return out


def _tag(v) -> str:
    """The topic suffix of a vehicle's findings: none for the model, `` (plant)``."""
    return "" if v.is_model else f" ({v.label})"


def _who(v, weight: bool) -> str:
    """How a plant finding starts: the plant's mass (and weight) beside the model's when
    they differ; empty for the model."""
    if v.is_model:
        return ""
    af, maf = v.airframe, v.mixer_airframe
    if af.mass_kg == maf.mass_kg:
        return f"{v.label}: "
    if weight:
        return (f"{v.label} {af.mass_kg:g} kg, weight {af.weight_N:.1f} N (model "
                f"{maf.mass_kg:g} kg, {maf.weight_N:.1f} N): ")
    return f"{v.label} {af.mass_kg:g} kg (model {maf.mass_kg:g} kg): "


def _thrust_findings(sc, v, data, findings):
    """Item 1 for vehicle ``v`` (:mod:`~octopid.analysis.check.vehicle`); its numbers go to
    ``data["thrust"]``.  Returns ``(thrust available, rotor bounds, U scale)``."""
    af = v.airframe
    failed = set(v.failed)
    n_act = af.n_rotors - len(failed)
    W = af.weight_N
    C = np.asarray(af.effectiveness, dtype=float)
    bounds, umax = _rotor_bounds(af, failed)
    t_rotor = n_act * af.c_T * af.speed_max_rad_s**2
    # the largest thrust with zero moments (equals t_rotor for a symmetric layout)
    t_trim, _ = _lp_extreme(C, 0, 1.0, [1, 2, 3], [0.0, 0.0, 0.0], bounds, umax)
    t_avail = t_trim if t_trim is not None else 0.0
    f_lo, f_hi = sc.limits.thrust_N
    tag = _tag(v)
    trim = v.trim_wrench
    if trim is None:
        findings.append(Finding(
            "blocking", f"thrust/weight{tag}",
            f"the model's mixer cannot trim the {v.label} at hover: the wrench its rotors make "
            "per wrench commanded is singular", {"effective_wrench_gain": v.effective}))
        data["thrust"] = {"n_rotors": af.n_rotors, "n_active": n_act, "mass_kg": af.mass_kg,
                          "weight_N": W, "trimmed": False}
        return t_avail, bounds, umax
    # hover through the mixer (eq. 20): the speeds the pseudo-inverse commands at hover (for
    # the plant: the wrench the trimmed loops command, allocated for the model)

    M = mixer_matrix(v.mixer_airframe.effectiveness, tuple(sorted(v.mixer_failed)))
    U_h = M @ trim
    act = np.array([k not in v.mixer_failed for k in range(af.n_rotors)])
    w_h = np.sqrt(np.clip(U_h[act], 0.0, None))
    w_hover = float(w_h.max())
    hover_inside = bool(np.all(U_h[act] >= af.speed_min_rad_s**2 - 1e-9)
                        and np.all(U_h[act] <= umax * (1 + 1e-12)))
    headroom = t_avail - W
    d = {
        "n_rotors": af.n_rotors, "n_active": n_act, "mass_kg": af.mass_kg, "weight_N": W,
        "rotor_thrust_N": t_rotor, "trim_thrust_N": t_avail, "thrust_to_weight": t_rotor / W,
        "F_Tmin_N": f_lo, "F_Tmax_N": f_hi,
        "hover_speed_rad_s": w_hover, "hover_speed_rpm": _rpm(w_hover),
        "hover_speed_pct_max": 100.0 * w_hover / af.speed_max_rad_s,
        "hover_thrust_pct_max": 100.0 * W / t_avail if t_avail > 0 else math.inf,
        "headroom_N": headroom, "headroom_pct_weight": 100.0 * headroom / W,
        "speed_max_rpm": sc.airframe.speed_max_rpm, "speed_min_rpm": sc.airframe.speed_min_rpm,
        "hover_inside_limits": hover_inside,
    }
    gain = v.thrust_gain
    if gain != 1.0:  # a plant whose rotors make another thrust than the mixer expects
        d.update(commanded_hover_thrust_N=float(trim[0]), thrust_gain=gain)
    data["thrust"] = d
    tw = t_rotor / W
    num = {k: d[k] for k in ("rotor_thrust_N", "trim_thrust_N", "thrust_to_weight", "weight_N",
                             "hover_speed_rpm", "hover_speed_pct_max", "headroom_N",
                             "headroom_pct_weight")}
    trimmed = abs(t_avail - t_rotor) > 1e-6 * t_rotor
    head = f"rotor-limited thrust {t_rotor:.1f} N (T/W {tw:.2f})"
    if trimmed:
        head += f", {t_avail:.1f} N (T/W {t_avail / W:.2f}) with zero moments"
    head = _who(v, weight=True) + head
    if t_avail < W:
        findings.append(Finding(
            "blocking", f"thrust/weight{tag}",
            f"{head} < weight {W:.1f} N at {sc.airframe.speed_max_rpm:g} RPM: the vehicle "
            "cannot hover", num))
    elif not hover_inside:
        findings.append(Finding(
            "blocking", f"thrust/weight{tag}",
            f"{head}, but the pseudo-inverse mixer (eq. 20) commands rotor speeds outside "
            f"{sc.airframe.speed_min_rpm:g}..{sc.airframe.speed_max_rpm:g} RPM at hover: eq. 22 "
            "clips them and the vehicle cannot hover level", num))
    else:
        sev = "warning" if headroom / W < HEADROOM_WARN else "ok"
        tail = (f"< {HEADROOM_WARN:.0%}: little thrust left to climb, tilt and steer at once"
                if sev == "warning" else "enough to climb, tilt and steer")
        findings.append(Finding(
            sev, f"thrust/weight{tag}",
            f"{head}; hover at {d['hover_speed_rpm']:.0f} RPM ({d['hover_speed_pct_max']:.1f} % "
            f"of {sc.airframe.speed_max_rpm:g}), headroom {headroom:.1f} N "
            f"({d['headroom_pct_weight']:.0f} % of the weight) {tail}",
            num))
    # eq. 25 saturation versus the rotors; F_Tc is a commanded thrust: the vehicle makes
    # gain F_Tc of it (gain 1 for the model) and its hover commands need = trim[0]
    need = float(trim[0])
    num = {"F_Tmax_N": f_hi, "F_Tmin_N": f_lo, "rotor_thrust_N": t_avail, "weight_N": W}
    weight = f"weight {W:.1f} N"
    who = _who(v, weight=False)
    made = ""
    if gain != 1.0:
        num.update(commanded_hover_thrust_N=need, thrust_gain=gain)
        weight = f"the {need:.1f} N its hover commands (weight {W:.1f} N)"
        made = f" (it makes {gain:.3f} of a commanded newton)"
    if f_hi < need:
        findings.append(Finding(
            "blocking", f"F_Tmax (eq. 25){tag}",
            f"{who}F_Tmax {f_hi:g} N < {weight}: the thrust saturation of eq. 25 does not "
            "let the vehicle hover", num))
    elif f_lo > need:
        findings.append(Finding(
            "blocking", f"F_Tmin (eq. 25){tag}",
            f"{who}F_Tmin {f_lo:g} N > {weight}: eq. 25 never lets the vehicle descend",
            num))
    elif gain * f_hi > t_avail:
        findings.append(Finding(
            "warning", f"F_Tmax (eq. 25){tag}",
            f"{who}rotor-limited thrust {t_avail:.1f} N (T/W {t_avail / W:.2f}) < F_Tmax "
            f"{f_hi:g} N{made}: the thrust saturation of eq. 25 may clip F_Tc but never limits what the "
            "rotors deliver; the rotors saturate first (eq. 22) and clipping them also distorts "
            "the moments", num))
    else:
        findings.append(Finding(
            "ok", f"F_Tmax (eq. 25){tag}",
            f"{who}F_Tmax {f_hi:g} N{made} <= rotor-limited thrust {t_avail:.1f} N: eq. 25 caps the "
            "collective before the rotors saturate", num))
    return t_avail, bounds, umax


def _moment_findings(sc, v, data, findings, bounds, umax):
    """Item 2 for vehicle ``v``: its rotors' moment capability at hover and what the mixer
    makes of a demand at each Table-4 limit; the numbers go to ``data["moments"]``."""
    af = v.airframe
    W = af.weight_N
    lim = sc.limits
    axes = (("roll", 1, "u_phi", lim.u_phi_Nm), ("pitch", 2, "u_theta", lim.u_theta_Nm),
            ("yaw", 3, "u_psi", lim.u_psi_Nm))
    out = {}

    failed = tuple(v.failed)
    tag, who = _tag(v), _who(v, weight=False)
    trim = v.trim_wrench
    capability = hover_moment_capability(af, failed)
    for name, row, uname, (umin, umax_t) in axes:
        neg, pos = capability[name]  # neg as a signed (negative) moment
        # what the mixer (eq. 20-22) makes of a demand at the Table-4 limit
        if v.is_model:
            tau = np.zeros(3)
            tau[row - 1] = umax_t
            ach = allocate_detailed(af, W, tau, sc.allocation.mode, failed).achieved
        else:  # the trimmed hover wrench with the limit on this axis, on the model's mixer
            gamma = np.array(trim, dtype=float)
            gamma[row] = umax_t
            w = allocate_detailed(v.mixer_airframe, float(gamma[0]), gamma[1:],
                                  sc.allocation.mode, v.mixer_failed).rotor_speeds_rad_s
            ach = v.produced(w)
        entry = {
            "capability_pos_Nm": pos, "capability_neg_Nm": neg,
            "limit_min_Nm": umin, "limit_max_Nm": umax_t,
            "demand_at_limit_achieved": {
                "thrust_N": float(ach[0]), "roll_Nm": float(ach[1]),
                "pitch_Nm": float(ach[2]), "yaw_Nm": float(ach[3]),
            },
        }
        out[name] = entry
        cap = min(pos, -neg)
        lim_abs = max(umax_t, -umin)
        over = max(umax_t / pos if pos > 0 else math.inf, -umin / -neg if neg < 0 else math.inf)
        entry["ratio_limit_to_capability"] = over
        num = {"capability_pos_Nm": pos, "capability_neg_Nm": neg, "limit_min_Nm": umin,
               "limit_max_Nm": umax_t, "ratio": over,
               "achieved_at_limit_Nm": float(ach[row]), "thrust_at_limit_N": float(ach[0])}
        if cap <= 0.0:
            findings.append(Finding(
                "blocking", f"moment {name}{tag}",
                f"{who}{name}: no {name} moment is available at hover: the rotors cannot hold "
                f"hover thrust {W:.1f} N with the other moments zero", num))
        elif over > 1.0 + 1e-9:
            findings.append(Finding(
                "warning", f"moment {name}{tag}",
                f"{who}{name}: Table-4 |{uname}| <= {lim_abs:g} N m but the rotors give at "
                f"most {pos:+.2f}/{neg:+.2f} N m at hover thrust ({over:.1f}x): eq. 27 may clip "
                f"{uname} but never limits what the rotors deliver; "
                f"a {umax_t:g} N m demand clips rotors (eq. 22), giving {ach[row]:.2f} N m and "
                f"thrust {ach[0]:.1f} N instead of {W:.1f} N", num))
        else:
            findings.append(Finding(
                "ok", f"moment {name}{tag}",
                f"{who}{name}: Table-4 |{uname}| <= {lim_abs:g} N m is within the "
                f"{pos:+.2f}/{neg:+.2f} N m the rotors give at hover thrust: eq. 27 binds "
                "before the rotors saturate", num))
    data["moments"] = out


def _tilt_findings(sc, v, data, findings, t_avail):
    """Item 3 for vehicle ``v``; the numbers go to ``data["tilt"]``."""
    af = v.airframe
    W = af.weight_N
    lim = sc.limits
    phi_m = max(abs(lim.phi_d_rad[0]), abs(lim.phi_d_rad[1]))
    th_m = max(abs(lim.theta_d_rad[0]), abs(lim.theta_d_rad[1]))
    # F_Tmax caps the commanded thrust; the vehicle makes thrust_gain of it (1 for the model)
    t_eff = min(t_avail, v.thrust_gain * lim.thrust_N[1])
    hold = math.acos(min(1.0, W / t_eff)) if t_eff > 0 else 0.0
    cc = math.cos(phi_m) * math.cos(th_m)
    combined = math.acos(cc)
    f_worst = W / cc  # eq. 23 with u_z = 0
    margin = (t_eff - f_worst) / f_worst
    a_up = t_eff * cc / af.mass_kg - af.gravity_m_s2
    d = {
        "phi_d_max_rad": phi_m, "theta_d_max_rad": th_m,
        "phi_d_max_deg": math.degrees(phi_m), "theta_d_max_deg": math.degrees(th_m),
        "combined_tilt_deg": math.degrees(combined), "hold_tilt_deg": math.degrees(hold),
        "F_Tc_worst_N": f_worst, "thrust_available_N": t_eff, "margin_pct": 100.0 * margin,
        "climb_accel_at_worst_tilt_m_s2": a_up,
    }
    data["tilt"] = d
    hold_txt = (f"rotors hold altitude up to {d['hold_tilt_deg']:.1f} deg tilt (acos(m g/T_max))"
                if t_eff > W else f"rotors cannot hold altitude even level ({t_eff:.1f} N < m g)")
    hold_txt = _who(v, weight=False) + hold_txt
    msg = (f"{hold_txt}; "
           f"phi_d/theta_d limits {d['phi_d_max_deg']:.1f}/{d['theta_d_max_deg']:.1f} deg "
           f"combine to {d['combined_tilt_deg']:.1f} deg where eq. 23 asks F_Tc {f_worst:.1f} N "
           f"of {t_eff:.1f} N")
    if f_worst > t_eff:
        sev = "blocking"
        msg += (f": at the tilt limits altitude cannot be held (short by {f_worst - t_eff:.1f} N),"
                " the vehicle sinks while it accelerates")
    elif margin < TILT_MARGIN_WARN:
        sev = "warning"
        msg += (f": only {100 * margin:.0f} % left, {a_up:.1f} m/s^2 of climb authority at the "
                "tilt limits (and less moment authority)")
    else:
        sev = "ok"
        msg += f": {100 * margin:.0f} % left, {a_up:.1f} m/s^2 of climb authority"
    findings.append(Finding(sev, f"tilt (eq. 23){_tag(v)}", msg, dict(d)))
