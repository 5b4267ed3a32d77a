"""Pre-flight check of a scenario: thrust, moment and tilt authority, linear loop stability.

:func:`run_check` looks at a :class:`~octopid.scenario.Scenario` without simulating it and
returns a :class:`CheckReport` of one-line :class:`Finding` s that say what each number
means for flight:

1. **Thrust** (eq. 8, 25): the rotor-limited total thrust ``n c_T w_max^2`` and the
   thrust-to-weight ratio against ``F_Tmax`` of Table 4, the hover rotor speed and the
   thrust headroom.
2. **Moments around hover** (eq. 18, 22, 27): the largest roll, pitch and yaw moment the
   rotors can produce while they hold the hover thrust and keep the two other moments at
   zero -- a linear program over ``U = w^2`` in ``[w_min^2, w_max^2]`` -- against the moment
   saturations ``u_phi``, ``u_theta``, ``u_psi`` of Table 4.
3. **Tilt** (eq. 23, 29): the tilt at which the rotors can still hold altitude,
   ``acos(m g / T_max)``, against the ``phi_d`` / ``theta_d`` saturation, and ``F_Tc`` at
   the combined worst tilt.
4. **Linear stability** of every loop linearised about hover and sampled with a zero-order
   hold at ``ts`` (python-control): closed-loop poles, gain and phase margins, for the
   classic PID and for every Expert-PID rule regime read as a linear controller.
5. **ts dependence**: item 4 for every sample time of ``ts_values``.
6. An overall **verdict**.

Items 1-5 are the **model**'s: the vehicle the controller and the mixer were designed on
(``[model]`` over ``[airframe]``).  Where the true vehicle (``[airframe]``) differs, items
1-4 are also given for the **plant** flown by that controller and mixer, wherever its
figures differ from the model's: each such finding (topic ``... (plant)``) follows the
model's finding of the same topic, its numbers are in ``data["plant"]`` (with
``data["plant"]["differs"]``), and the verdict counts it.  A scenario whose model is its
plant gives exactly the report it gave before the model existed.

The package is split by concern: :mod:`~octopid.analysis.check.feasibility` (items 1-3, the linear
programs), :mod:`~octopid.analysis.check.linear` (items 4-5; its docstring gives the linear models,
the controllers and how the margins are computed), :mod:`~octopid.analysis.check.vehicle` (the
model and the plant, and what the model's design does on the plant) and
:mod:`~octopid.analysis.check.table` (:class:`Finding`, :class:`CheckReport`, :func:`render`).
"""

from __future__ import annotations

import sys

from ...output.files import json_ready
from ...validate import real
from .feasibility import (
    HEADROOM_WARN,
    TILT_MARGIN_WARN,
    _moment_findings,
    _thrust_findings,
    _tilt_findings,
    hover_moment_capability,
)
from .linear import (
    NEAR_EQUILIBRIUM,
    _controller_findings,
    _differing_loops,
    _linear_findings,
    _loop_setup,
    _sweep_findings,
    analyse_loop,
    controller_regimes,
    double_integrator,
    pid_controller,
)
from .remembered import remembered_blocking
from .table import SEVERITIES, CheckReport, Finding, render
from .vehicle import model_differences, model_vehicle, plant_vehicle

__all__ = [
    "SEVERITIES",
    "DEFAULT_TS_VALUES",
    "HEADROOM_WARN",
    "NEAR_EQUILIBRIUM",
    "TILT_MARGIN_WARN",
    "Finding",
    "CheckReport",
    "run_check",
    "blocking_findings",
    "preflight",
    "render",
    "pid_controller",
    "double_integrator",
    "analyse_loop",
    "controller_regimes",
    "hover_moment_capability",
]

DEFAULT_TS_VALUES = (0.0001, 0.0005, 0.001, 0.002, 0.005, 0.01)


def run_check(scenario, ts_values=DEFAULT_TS_VALUES) -> CheckReport:
    """Check a scenario without simulating it (items 1-6 of the module docstring).

    Parameters
    ----------
    scenario : octopid.scenario.Scenario
        From :func:`octopid.load_scenario`.
    ts_values : sequence of float, optional
        Sample times (s) of the ts sweep (item 5); the scenario's own ``timing.ts_s`` is
        used for item 4.

    Returns
    -------
    CheckReport
    """
    ts_values = tuple(sorted(real(f"ts_values[{i}]", t, lo=0.0, lo_open=True,
                                  expected="a sample time > 0 s") for i, t in enumerate(ts_values)))
    if not ts_values:
        raise ValueError("ts_values: got no sample time; expected sample times > 0 s")
    ts = float(scenario.timing.ts_s)
    findings: list[Finding] = []
    data: dict = {"scenario": scenario.name, "ts_s": ts, "ts_values": list(ts_values),
                  "allocation": scenario.allocation.mode}
    model = model_vehicle(scenario)
    t_avail, bounds, umax = _thrust_findings(scenario, model, data, findings)
    _moment_findings(scenario, model, data, findings, bounds, umax)
    _tilt_findings(scenario, model, data, findings, t_avail)
    setup = None
    if scenario.controller.kind != "cascade":  # items 4-5 are the cascade's loops
        _controller_findings(scenario, data, findings)
        af = scenario.airframe.airframe
        lag = 0.5 * (af.motor_time_constant_s + af.motor_time_constant_down)
    else:
        setup, lag = _loop_setup(scenario, model)
        _linear_findings(setup, lag, data, findings, ts)
        _sweep_findings(scenario, data, findings, setup, lag, ts_values, ts)
    differs = model_differences(scenario)
    if differs:
        findings = _with_plant(scenario, data, findings, differs, setup, ts)
    data["linear_model"] = {
        "psi_rad": 0.0, "motor_time_constant_s": lag,
        "navigation": "exact ZOH of moment -> (angle, position) with the attitude loop "
                      "closed in discrete time; u_x, u_y are angles in rad (eq. 29)",
        "near_equilibrium_regimes": list(NEAR_EQUILIBRIUM),
    }
    blocking = [f for f in findings if f.severity == "blocking"]
    warns = [f for f in findings if f.severity == "warning"]
    if blocking:
        sev = "blocking"
        msg = (f"{len(blocking)} blocking ({', '.join(f.topic for f in blocking)}); "
               f"{len(warns)} warnings: do not expect this scenario to fly as configured")
    elif warns:
        sev = "warning"
        msg = (f"no blocking finding; {len(warns)} warnings ({', '.join(f.topic for f in warns)}):"
               " expected to fly, with reduced margins")
    else:
        sev = "ok"
        msg = "no blocking finding and no warning: thrust, moments, tilt and linear loops are fine"
    findings.append(Finding(sev, "verdict", msg, {
        "blocking": [f.topic for f in blocking], "warnings": [f.topic for f in warns]}))
    return CheckReport(scenario_name=scenario.name, findings=findings, data=data)


def blocking_findings(scenario) -> list[Finding]:
    """The blocking findings of :func:`run_check` for ``scenario`` (items 1-4 at its own
    ``timing.ts_s``; the ts sweep of item 5 never blocks, so it is not run): what
    ``octopid run`` prints before it flies, and refuses with ``--strict``."""
    return run_check(scenario, ts_values=(float(scenario.timing.ts_s),)).blocking


def preflight(scenario, strict: bool = False) -> list[str]:
    """``octopid run`` before it flies: one ``octopid: warning: check: TOPIC: ...`` line on
    stderr per blocking finding (thrust below weight, a loop unstable at this ts, ...); the
    flight still runs, it may be the point of the experiment.  With ``strict``
    (``--strict``) a ValueError instead (one line, exit 2, before any file is written).
    Returns the lines printed.  The findings of a scenario run before on this machine (the
    same sources and libraries) are read back (:mod:`.remembered`), not computed again."""
    found = remembered_blocking(scenario, blocking_findings)
    if found and strict:
        raise ValueError(
            f"--strict: octopid check finds {len(found)} blocking finding(s) in "
            f"{scenario.name!r} ({', '.join(topic for topic, _ in found)}); expected none (run "
            "'octopid check' for the reasons, or fly without --strict)")
    lines = [f"octopid: warning: check: {topic}: {' '.join(message.split())}"
             for topic, message in found]
    if lines:
        sys.stderr.write("".join(line + "\n" for line in lines))
        sys.stderr.flush()
    return lines


def _with_plant(scenario, data, findings, differs, model_setup, ts) -> list[Finding]:
    """Items 1-4 for the plant flown by the model's controller and mixer, where its numbers
    differ from the model's: each plant finding (topic ``... (plant)``) follows the model's
    finding of the same topic, the numbers go to ``data["plant"]``."""
    plant = plant_vehicle(scenario)
    pdata: dict = {"differs": differs,
                   "note": "the top-level figures are the model's (what the controller and the "
                           "mixer were designed on); these are the plant's, flown by them",
                   "effective_wrench_gain": plant.effective}
    groups: list[tuple[str, list[Finding]]] = []  # (data key, findings), kept where they differ
    scratch: dict = {}
    f_thrust: list[Finding] = []
    t_avail, bounds, umax = _thrust_findings(scenario, plant, scratch, f_thrust)
    groups.append(("thrust", f_thrust))
    if plant.trim_wrench is not None:
        f_mom: list[Finding] = []
        _moment_findings(scenario, plant, scratch, f_mom, bounds, umax)
        groups.append(("moments", f_mom))
        f_tilt: list[Finding] = []
        _tilt_findings(scenario, plant, scratch, f_tilt, t_avail)
        groups.append(("tilt", f_tilt))
    extra: list[Finding] = []
    for key, fs in groups:
        if plant.trim_wrench is None or json_ready(scratch[key]) != json_ready(data[key]):
            pdata[key] = scratch[key]
            extra += fs
    if model_setup is None:
        pdata["linear_note"] = (f"the {scenario.controller.kind} controller's closed loop is "
                                "analysed on the model only")
    elif plant.trim_wrench is not None:
        setup, lag = _loop_setup(scenario, plant)
        loops = _differing_loops(setup, model_setup)
        if loops:
            _linear_findings(setup, lag, pdata, extra, ts, loops=loops, tag=" (plant)")
    data["plant"] = pdata
    # each plant finding right after the model's finding of the same topic
    after: dict[str, list[Finding]] = {}
    for f in extra:
        after.setdefault(f.topic.removesuffix(" (plant)"), []).append(f)
    out: list[Finding] = []
    for f in findings:
        out.append(f)
        out += after.pop(f.topic, [])
    for fs in after.values():  # a plant topic the model has not (e.g. F_Tmin for one only)
        out += fs
    return out
