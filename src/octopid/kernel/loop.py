"""The compiled closed loop: trajectory -> sensors -> controller -> mixer -> RK4 physics.

One control period is two compiled steps shared by every entry point (the single run of
:mod:`.sim`, the batch kernel of :mod:`.batch` and the Gymnasium environment):

* :func:`_control` at ``t_i = i ts``: the faults whose time has come, the reference, the
  wind, the measured state (``[sensors] kind = "state"``: ``world.sensors``; the sensor suite
  and the EKF: ``kernel.ins.ins_step``), the controller (Sec. 4 cascade) and the mixer
  (eq. 18-22);
* :func:`_physics`: ``substeps`` RK4 steps of ``ts / substeps`` with the rotor commands
  held (zero-order hold), through the first-order motor lag if enabled, then the ground.

:func:`run_steps` advances a flight (a :class:`~.work.Work`) over a range of control steps,
so a caller can run a long flight in chunks.  Divergence (:func:`divergence_check`) is
detected after every control period: a non-finite state, a roll or pitch beyond
``max_tilt``, or a position farther than ``max_position_error`` from the reference; a
diverged estimator (``Status.ESTIMATOR_DIVERGED``) ends the flight at that step too.

Layer: kernel.  Imports the compiled steps of world, vehicle, mission and control, and the
work layout of :mod:`.work`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..control.layout import EXT_W, R_PSI, R_X, R_Y, R_Z, RULE
from ..jit import step_jit, step_jit_inline
from ..mission.trajectory import reference_into
from ..vehicle.allocation import MODE_DIRECT, MODES, clip_row, direct_row, prioritized_row
from ..vehicle.dynamics import (
    P_B,
    esc_command,
    motor_dynamics_on,
    rk4_const,
    rk4_const_aero,
    rk4_lag_aero,
    wrench_of_speeds,
)
from ..vehicle.model import MODEL_G, MODEL_MASS
from ..world.aero import AE_ON, aero_sums
from ..world.faults import faults_update
from ..world.ground import GROUND_CRASHED, ground_contact
from ..world.rng import STREAM_SENSORS, STREAM_WIND
from ..world.sensors import sense_state
from ..world.wind import W_TURB, wind_advance_at, wind_sample
from .inflight import _accumulate
from .ins import EKF_DIVERGED, ins_log_row, ins_step
from .spec import control_law, when
from .work import (
    FV_F,
    FV_F_CMD,
    FV_T_END,
    FV_TX,
    FV_TY,
    FV_TZ,
    IV_DETECTED,
    IV_FLAGS,
    IV_STATUS,
    IV_STEP,
    ST_CRASHED,
    ST_ESTIMATOR,
    ST_NONFINITE,
    ST_OK,
    ST_POSITION,
    ST_TILT,
)

__all__ = ["run_steps", "divergence_check"]

MODE_CLIP = MODES["clip"]


# The step functions take plain arrays, not the Bundle / Work tuples, and they and this loop
# are compiled without numba's reference counting (``jit.step_jit``: none of them allocates).
# numba reference-counts an array each time a function takes it out of a tuple or receives
# it; even on a borrowed view (``kernel.borrow.borrow``, no owner) each count is a call into
# the runtime, and those calls and the register spills around them cost more than the
# arithmetic (``octopid.jit``; docs/architecture.md).  So the kernels take the tuples apart
# once per call, before the loop, and the loop body calls these steps with the arrays.


# What is compiled where (compile seconds against step nanoseconds, docs/architecture.md):
# the loop skeleton below is compiled once per KernelSpec; every sizeable step is a
# function of its own (``@njit`` without ``inline``), compiled once per argument types and
# cached, so the single run, the batch, the gym env and every spec share its machine code and
# pay one call per use.  Only the few-line steps are inlined.


@step_jit
def _faults(t, fp, applied, health, stuck, w_now, plant0, plant, iv):
    """Apply the rotor faults due at ``t`` to the true plant; update the mixer's knowledge."""
    iv[IV_DETECTED] = faults_update(fp, t, applied, health, stuck, w_now)
    n = health.shape[0]
    for r in range(4):  # C_A rows f, tau_phi, tau_theta, tau_psi: column k scaled by health
        base = P_B + r * n
        for k in range(n):
            plant[base + k] = plant0[base + k] * health[k]


@njit(cache=True, error_model="numpy", inline="always")
def _control(spec, i, ts, traj, plant, model, allocs, alloc_mode, par, lim, ff, ctrl,
             s, st, cst, ref, u, gamma, att, w_cmd, iv, fv, s1, s2, s3):
    """The control law at step ``i`` (t = i ts) on the state ``s`` the controller sees:
    reference, controller, mixer (with the allocator row of the faults detected so far).

    Leaves the reference, the outputs, the wrench command and the rotor commands in the
    work arrays.
    """
    t = i * ts
    _reference(traj, t, ref)
    f_cmd, flags = control_law(spec, s, ref, par, st, lim, ff, ctrl, cst, model[MODEL_MASS],
                               model[MODEL_G], model, ts, u, gamma, att)
    if alloc_mode == MODE_DIRECT:  # rotor speeds set by the caller (octopid.gym): no mixer
        flags |= direct_row(cst, EXT_W, allocs, iv[IV_DETECTED], w_cmd)
    elif alloc_mode == MODE_CLIP:
        flags |= clip_row(gamma, allocs, iv[IV_DETECTED], w_cmd)
    else:  # the prioritized mixer, compiled only into the kernels of flights that use it
        flags |= int(when(spec, "prioritized", prioritized_row,
                          (gamma, allocs, iv[IV_DETECTED], w_cmd, s1, s2, s3)))
    iv[IV_FLAGS] = flags
    fv[FV_F_CMD] = f_cmd


@step_jit_inline
def _wind_sample(wp, ws, t, wind):
    wind_sample(wp, ws, t, wind)


@step_jit_inline
def _wind_advance(wp, ws, rng, s):
    wind_advance_at(wp, ws, rng, s)


@step_jit_inline
def _sense_state(sp, ss, rng, s, s_meas):
    sense_state(sp, ss, rng, s, s_meas)


@step_jit_inline
def _ins_log_row(ins, insp, row):
    ins_log_row(ins, insp, row)


@step_jit_inline
def _aero_sums(aero, w_drag, a6):
    aero_sums(aero, w_drag, a6)


@step_jit_inline
def _accumulate_step(acc, t, ts, s, ref, flags, st, w_cmd, thrust, ctrl_kind, par):
    _accumulate(acc, t, ts, s, ref, flags, st, w_cmd, thrust, ctrl_kind, par)


@step_jit_inline
def _reference(traj, t, ref):
    reference_into(traj, t, ref)


@njit(cache=True, error_model="numpy", inline="always")
def _ins_diverged(i, ts, insp, ins, rng, s, s_est):
    """The sensor suite and the EKF at step ``i``; the estimate into ``s_est``; True if the
    filter diverged."""
    return ins_step(i, ts, insp, ins, rng, s, s_est) == EKF_DIVERGED


@njit(cache=True, error_model="numpy", inline="always")
def _rotor_wrench(i, ts, plant, w_cmd, stuck, w_phys, fv):
    """The speeds the rotors are commanded to through the ESCs (``dynamics.esc_command``: their
    update rate and resolution; a stuck rotor holds its speed) and the wrench they produce
    on the true plant, into ``fv``."""
    for k in range(w_cmd.shape[0]):
        w_phys[k] = esc_command(plant, i, ts, w_cmd[k], w_phys[k]) if math.isnan(stuck[k]) else stuck[k]
    f, tx, ty, tz = wrench_of_speeds(plant, w_phys)
    fv[FV_F] = f
    fv[FV_TX] = tx
    fv[FV_TY] = ty
    fv[FV_TZ] = tz


@njit(cache=True, error_model="numpy", inline="always")
def divergence_check(s, ref, max_tilt, max_pos_err):
    """Status of the state at the current step (0: fine)."""
    for j in range(12):
        if not math.isfinite(s[j]):
            return ST_NONFINITE
    if abs(s[6]) > max_tilt or abs(s[7]) > max_tilt:
        return ST_TILT
    dx = s[0] - ref[R_X]
    dy = s[1] - ref[R_Y]
    dz = s[2] - ref[R_Z]
    if dx * dx + dy * dy + dz * dz > max_pos_err * max_pos_err:
        return ST_POSITION
    return ST_OK


@njit(cache=True, error_model="numpy", inline="always")
def _lag_substep(s, w, w_phys, plant, h, s_next, w_next, k1, k2, k3, k4, tmp, wbuf, aero, wind,
                 a6):
    """One RK4 substep through the motor lag; the rotor speeds advance too."""
    rk4_lag_aero(s, w, w_phys, plant, h, s_next, w_next, k1, k2, k3, k4, tmp, wbuf, aero, wind,
                  a6)
    for k in range(w.shape[0]):
        w[k] = w_next[k]


@njit(cache=True, error_model="numpy", inline="always")
def _const_substep(spec, s, f, tx, ty, tz, plant, h, s_next, k1, k2, k3, k4, tmp, aero, wind, a6):
    """One RK4 substep with the rotor wrench held: with the drag if this flight has it (code
    compiled only if the spec has it), else the plain rigid body."""
    if aero[AE_ON] != 0.0:
        when(spec, "aero", rk4_const_aero, (s, f, tx, ty, tz, plant, h, s_next, k1, k2, k3, k4,
                                            tmp, aero, wind, a6))
    else:
        rk4_const(s, f, tx, ty, tz, plant, h, s_next, k1, k2, k3, k4, tmp)


@step_jit_inline
def _crashed(ground, s):
    return ground_contact(ground, s) == GROUND_CRASHED


@njit(cache=True, error_model="numpy", inline="always")
def _physics(spec, i, ts, substeps, plant, aero, wind, ground, s, w, w_phys, w_drag, health, fv,
             s_next, w_next, k1, k2, k3, k4, tmp, wbuf, a6):
    """Advance the plant over control period ``i`` with the rotor commands and the wind held,
    then the ground contact after every substep.  Returns the status (a crash ends it)."""
    h = ts / substeps
    has_ground = ground.shape[0] > 0
    lag = motor_dynamics_on(plant)
    if aero[AE_ON] != 0.0:  # the rotor speeds are held over the period: their drag sums too
        for k in range(w_phys.shape[0]):  # the speeds the rotor drag sees (only the drag reads them)
            w_drag[k] = math.sqrt(health[k]) * w_phys[k]
        when(spec, "aero", _aero_sums, (aero, w_drag, a6))
    f = fv[FV_F]
    tx = fv[FV_TX]
    ty = fv[FV_TY]
    tz = fv[FV_TZ]
    for j in range(substeps):
        if lag:  # the gates compile what the spec may need; the flight's own values choose
            when(spec, "lag", _lag_substep, (s, w, w_phys, plant, h, s_next, w_next, k1, k2, k3,
                                             k4, tmp, wbuf, aero, wind, a6))
        else:
            _const_substep(spec, s, f, tx, ty, tz, plant, h, s_next, k1, k2, k3, k4, tmp, aero,
                           wind, a6)
        for m in range(12):
            s[m] = s_next[m]
        if has_ground and when(spec, "ground", _crashed, (ground, s)):
            fv[FV_T_END] = i * ts + (j + 1) * h
            return ST_CRASHED
    return ST_OK


@step_jit_inline
def _log_row(i, ts, s, ref, att, u, st, gamma, w_cmd, iv, fv, l_t, l_state, l_ref, l_u,
             l_moments, l_thrust_cmd, l_thrust_sat, l_thrust, l_rotor_speed, l_sat, l_rule):
    l_t[i] = i * ts
    for j in range(12):
        l_state[i, j] = s[j]
    l_ref[i, 0] = ref[R_X]
    l_ref[i, 1] = ref[R_Y]
    l_ref[i, 2] = ref[R_Z]
    l_ref[i, 3] = ref[R_PSI]
    l_ref[i, 4] = att[0]
    l_ref[i, 5] = att[1]
    for j in range(6):
        l_u[i, j] = u[j]
        l_rule[i, j] = np.int8(st[j, RULE])
    l_moments[i, 0] = gamma[1]
    l_moments[i, 1] = gamma[2]
    l_moments[i, 2] = gamma[3]
    l_thrust_cmd[i] = fv[FV_F_CMD]
    l_thrust_sat[i] = gamma[0]
    for k in range(w_cmd.shape[0]):
        l_rotor_speed[i, k] = w_cmd[k]
    l_thrust[i] = fv[FV_F]
    l_sat[i] = iv[IV_FLAGS]


@step_jit
def run_steps(spec, b, wk, lg, acc, i_end):
    """Advance a flight from step ``wk.iv[IV_STEP]`` up to (excluding) ``i_end``.

    ``spec`` is the flight's :class:`~.spec.KernelSpec` (``spec.spec_of(b)``): numba compiles
    one specialisation of this loop per spec, with only the features the spec turns on.

    Per control step ``i`` (t_i = i ts): the faults due, the wind, the measured state, the
    control law and the mixer, the logs / accumulator, the divergence check, then the
    physics over the period (and the ground) and the turbulence filters.  Row ``i`` of the
    logs holds the state at ``t_i`` and the control computed from it; logs with zero rows
    are not written.  ``acc`` (``inflight.NACC`` floats, or empty) accumulates the
    per-flight metrics of every step (the batch kernel's output instead of logs).
    Returns the status; on a divergence the last row written is the diverged one and
    ``wk.iv[IV_STEP]`` is the number of rows; on a crash the last row is the step before
    it and ``wk.s`` the state at touchdown.
    """
    # the tuples taken apart once (see the note above _faults)
    ts = b.ts
    substeps = b.substeps
    n_steps = b.n_steps
    traj = b.traj
    plant0 = b.plant
    model = b.model
    allocs = b.allocs
    alloc_mode = b.alloc_mode
    ctrl_kind = b.ctrl_kind
    par = b.par
    lim = b.lim
    ff = b.ff
    ctrl = b.ctrl
    wp = b.wind
    aero = b.aero
    sp = b.sensors
    insp = b.ins
    fp = b.faults
    ground = b.ground
    max_tilt = b.max_tilt_rad
    max_pos_err = b.max_position_error_m
    s = wk.s
    w = wk.w
    st = wk.st
    cst = wk.cst
    s_meas = wk.s_meas
    ref = wk.ref
    u = wk.u
    gamma = wk.gamma
    att = wk.att
    w_cmd = wk.w_cmd
    w_phys = wk.w_phys
    w_drag = wk.w_drag
    plant = wk.plant
    health = wk.health
    stuck = wk.stuck
    applied = wk.applied
    wind = wk.wind
    ws = wk.ws
    ss = wk.ss
    ins = wk.ins
    rng = wk.rng
    rng_wind = rng[STREAM_WIND]
    rng_sensors = rng[STREAM_SENSORS]
    iv = wk.iv
    fv = wk.fv
    s_next = wk.s_next
    w_next = wk.w_next
    k1 = wk.k1
    k2 = wk.k2
    k3 = wk.k3
    k4 = wk.k4
    tmp = wk.tmp
    a6 = wk.a6
    s1 = wk.s1
    s2 = wk.s2
    s3 = wk.s3
    wbuf = wk.wbuf
    l_t = lg.t
    l_state = lg.state
    l_ref = lg.ref
    l_u = lg.u
    l_moments = lg.moments
    l_thrust_cmd = lg.thrust_cmd
    l_thrust_sat = lg.thrust_sat
    l_thrust = lg.thrust
    l_rotor_speed = lg.rotor_speed
    l_sat = lg.sat
    l_rule = lg.rule
    l_wind = lg.wind
    l_measured = lg.measured
    l_health = lg.health
    l_estimate = lg.estimate
    logging = l_t.shape[0] > 0
    acc_v = acc
    accumulating = acc_v.shape[0] > 0
    has_faults = fp.shape[0] > 0
    has_wind = wp.shape[0] > 0
    has_sensors = sp.shape[0] > 0
    has_ins = insp.shape[0] > 0
    lag = motor_dynamics_on(plant0)

    i = iv[IV_STEP]
    last = min(i_end, n_steps + 1)
    while i < last:
        t = i * ts
        # a gate compiles a step only if the spec may need it; the flight's own data decide
        # whether it runs (a batch's spec covers every flight of the batch)
        if has_faults:
            when(spec, "faults", _faults, (t, fp, applied, health, stuck, w if lag else w_phys,
                                           plant0, plant, iv))
        if has_wind:
            when(spec, "wind", _wind_sample, (wp, ws, t, wind))
        sm = s_meas if has_sensors or has_ins else s
        ins_ok = True
        if has_sensors:
            when(spec, "state_sensors", _sense_state, (sp, ss, rng_sensors, s, s_meas))
        elif has_ins:  # the sensor suite and the filter: the controller flies on the estimate
            ins_ok = not when(spec, "ins", _ins_diverged, (i, ts, insp, ins, rng, s, s_meas))
        _control(spec, i, ts, traj, plant, model, allocs, alloc_mode, par, lim, ff, ctrl,
                 sm, st, cst, ref, u, gamma, att, w_cmd, iv, fv, s1, s2, s3)
        _rotor_wrench(i, ts, plant, w_cmd, stuck, w_phys, fv)
        if logging:
            _log_row(i, ts, s, ref, att, u, st, gamma, w_cmd, iv, fv, l_t, l_state, l_ref, l_u,
                     l_moments, l_thrust_cmd, l_thrust_sat, l_thrust, l_rotor_speed, l_sat,
                     l_rule)
            if l_wind.shape[0] > 0:
                for j in range(3):
                    l_wind[i, j] = wind[j]
            if l_measured.shape[0] > 0:
                for j in range(12):
                    l_measured[i, j] = sm[j]
            if l_health.shape[0] > 0:
                for k in range(health.shape[0]):
                    l_health[i, k] = health[k]
            if l_estimate.shape[0] > 0:
                when(spec, "ins", _ins_log_row, (ins, insp, l_estimate[i]))
        if accumulating:
            _accumulate_step(acc_v, t, ts, s, ref, iv[IV_FLAGS], st, w_cmd, fv[FV_F], ctrl_kind,
                             par)
        status = divergence_check(s, ref, max_tilt, max_pos_err)
        if status == ST_OK and not ins_ok:
            status = ST_ESTIMATOR
        fv[FV_T_END] = t
        if status == ST_OK and i < n_steps:
            status = _physics(spec, i, ts, substeps, plant, aero, wind, ground, s, w, w_phys,
                              w_drag, health, fv, s_next, w_next, k1, k2, k3, k4, tmp, wbuf, a6)
            if has_wind and wp[W_TURB] != 0.0:
                when(spec, "wind", _wind_advance, (wp, ws, rng_wind, s))
        if status != ST_OK:
            iv[IV_STEP] = i + 1
            iv[IV_STATUS] = status
            return status
        i += 1
    iv[IV_STEP] = i
    return ST_OK
