"""The one dispatch from a scenario's controller kind to its compiled control law.

Every kind maps the measured state and the reference (position, yaw, velocity and
acceleration, ``control.layout.R_*``) to the wrench command ``gamma = [F_T, tau_phi,
tau_theta, tau_psi]`` for the same mixer, and reports the saturation flags it applied.
A new kind adds its module, its scenario model and one entry in ``STEP_OF_KIND``.

=================  ====  ==========================================================
kind               code  module
=================  ====  ==========================================================
``"cascade"``      0     ``control.cascade``: Sec. 4, six classic or expert axes
``"se3"``          1     ``control.se3``: Lee, Leok & McClamroch (2010)
``"lqr"``          2     ``control.lqr``: LQR on the hover linearisation
(external)         3     the wrench in ``cst[EXT_GAMMA:EXT_GAMMA + 4]``, written by a
                         caller between steps (``octopid.gym``); not a scenario kind
``"px4"``          4     ``control.px4``: PX4's multicopter cascade (position P, velocity
                         PID, quaternion attitude P, body-rate PID), PX4's parameters
=================  ====  ==========================================================
"""

from __future__ import annotations

from numba import njit

from ..jit import step_jit_inline
from .cascade import cascade_step
from .layout import (
    CTRL_CASCADE,
    CTRL_EXTERNAL,
    CTRL_LQR,
    CTRL_PX4,
    CTRL_SE3,
    EXT_GAMMA,
    L_THRUST_MAX,
    L_THRUST_MIN,
    L_U_PHI_MAX,
    L_U_PHI_MIN,
    L_U_PSI_MAX,
    L_U_PSI_MIN,
    L_U_THETA_MAX,
    L_U_THETA_MIN,
)
from .lqr import lqr_step
from .px4 import px4_step
from .saturate import SAT_MOMENT, SAT_THRUST_CMD, sat
from .se3 import se3_step

__all__ = ["external_step", "CONTROLLER_KINDS", "CONTROLLER_NAMES",
           "STEP_OF_KIND"]

#: scenario name of each controller kind -> its code in the bundle (``Bundle.ctrl_kind``)
CONTROLLER_KINDS = {"cascade": CTRL_CASCADE, "se3": CTRL_SE3, "lqr": CTRL_LQR, "px4": CTRL_PX4}
#: code -> name (``"external"``: the gym's wrench)
CONTROLLER_NAMES = {**{v: k for k, v in CONTROLLER_KINDS.items()}, CTRL_EXTERNAL: "external"}


@njit(cache=True, error_model="numpy", inline="always")
def external_step(cst, lim, u_out, gamma_out, att_ref_out):
    """``CTRL_EXTERNAL``: the wrench set by the caller, saturated to the Table-4 limits.

    ``u_out`` receives the wrench as given (and two zeros), ``att_ref_out`` zeros.
    """
    f, c1 = sat(cst[EXT_GAMMA], lim[L_THRUST_MIN], lim[L_THRUST_MAX])
    m1, c2 = sat(cst[EXT_GAMMA + 1], lim[L_U_PHI_MIN], lim[L_U_PHI_MAX])
    m2, c3 = sat(cst[EXT_GAMMA + 2], lim[L_U_THETA_MIN], lim[L_U_THETA_MAX])
    m3, c4 = sat(cst[EXT_GAMMA + 3], lim[L_U_PSI_MIN], lim[L_U_PSI_MAX])
    flags = SAT_THRUST_CMD if c1 else 0
    if c2 or c3 or c4:
        flags |= SAT_MOMENT
    for j in range(4):
        u_out[j] = cst[EXT_GAMMA + j]
    u_out[4] = 0.0
    u_out[5] = 0.0
    gamma_out[0] = f
    gamma_out[1] = m1
    gamma_out[2] = m2
    gamma_out[3] = m3
    att_ref_out[0] = 0.0
    att_ref_out[1] = 0.0
    return cst[EXT_GAMMA], flags


# The kinds under one signature, so the kernel calls the spec's kind (``kernel.spec.control_law``)
# and compiles that kind only:
#
#   step(s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts,
#        u_out, gamma_out, att_ref_out) -> (thrust command before saturation in N, flag bits)
#
#   s (12,) measured state; ref (NREF,) reference; par, st, lim, ff: the cascade's axis rows,
#   their states, the Table-4 limits, the feed-forward (lim is used by every kind); ctrl, cst:
#   parameters and state of another kind (empty for the cascade); model_mass, model_g, model:
#   what the controller believes (vehicle.model.MODEL_*); ts: control period, s; u_out (6,),
#   gamma_out (4,), att_ref_out (2,): outputs (the kind's controller outputs, the saturated
#   wrench, the desired roll/pitch).

@step_jit_inline
def _cascade(s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts, u_out,
             gamma_out, att_ref_out):
    return cascade_step(s, ref, par, st, lim, ff, model_mass, model_g, ts, u_out, gamma_out,
                        att_ref_out)


@njit(cache=True, error_model="numpy", inline="always")
def _se3(s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts, u_out, gamma_out,
         att_ref_out):
    return se3_step(s, ref, ctrl, cst, lim, model_mass, model_g, model, ts, u_out, gamma_out,
                    att_ref_out)


@njit(cache=True, error_model="numpy", inline="always")
def _lqr(s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts, u_out, gamma_out,
         att_ref_out):
    return lqr_step(s, ref, ctrl, cst, lim, model_mass, model_g, ts, u_out, gamma_out,
                    att_ref_out)


@njit(cache=True, error_model="numpy", inline="always")
def _px4(s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts, u_out, gamma_out,
         att_ref_out):
    return px4_step(s, ref, ctrl, cst, lim, model_g, ts, u_out, gamma_out, att_ref_out)


@njit(cache=True, error_model="numpy", inline="always")
def _external(s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts, u_out,
              gamma_out, att_ref_out):
    return external_step(cst, lim, u_out, gamma_out, att_ref_out)


#: code -> the kind's step under the common signature above
STEP_OF_KIND = {CTRL_CASCADE: _cascade, CTRL_SE3: _se3, CTRL_LQR: _lqr, CTRL_PX4: _px4,
                CTRL_EXTERNAL: _external}
