"""What ``octopid tune --robust`` searches: one declared space per controller kind.

Every space is a list of named parameters searched on a log10 scale between stated bounds,
and a map from a point to the scenario overrides that set those gains.  The optimiser sees
the unit cube (each parameter's log10 range mapped to [0, 1]); :meth:`RobustSpace.start`
is the base scenario's own gains where the space can express them (the search starts from
the gains the base flies), else the middle of the range.

Spaces
------
``expert``, ``classic``, ``structured``
    The cascade's spaces of ``octopid tune`` (:data:`octopid.analysis.tune.SPACES`: 18, 9
    and 27 parameters); the yaw loop keeps the base scenario's PID.
``px4``
    PX4's multicopter parameters (``control.px4_params``), within PX4's own ranges (what a
    user can set in QGroundControl): position P, velocity P / I / D (horizontal and
    vertical), attitude P (roll = pitch, yaw) and rate P / I / D (roll = pitch; the
    octocopter is symmetric, J_xx = J_yy), yaw-rate P: 13 parameters.  Every other PX4
    parameter keeps the base's value (PX4's default).
``se3``
    The gains of Lee et al. (2010) per direction: ``kx``, ``kv`` (horizontal, vertical),
    ``kR``, ``kOmega`` (roll = pitch, yaw) and the position integral ``ki``: 9 parameters,
    each within a factor 30 of the base's model-derived gain (``control.se3.model_gains``).
``lqr``
    The diagonal of Q (position, velocity, attitude, rates: horizontal / roll-pitch and
    vertical / yaw; the position integral): 9 parameters, two decades either side of the
    base's weights; R stays the base's (Bryson's rule on the model's authority), so the
    ratio Q/R, which sets the gains, is what is searched.

``--bounds NAME=LO:HI`` narrows or moves a parameter's range (linear units); the map of a
point to overrides is the only place a space touches the scenario.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ..analysis.tune import SPACES as CASCADE_SPACES
from ..analysis.tune import Param
from ..control.px4_params import PX4_PARAMS
from ..scenario.core import load_scenario
from ..scenario.sections.controller import LQRSpec

__all__ = ["RobustSpace", "SpaceError", "SPACE_NAMES", "robust_space", "parse_bounds"]


class SpaceError(ValueError):
    """A search space that cannot be searched; ``str()`` is one line."""


@dataclass(frozen=True)
class RobustSpace:
    """A named search space: ``params`` (log10 bounds) and ``overrides(values)``.

    ``values`` maps each parameter name to its value (linear units); ``overrides`` returns
    the ``{dotted key: value}`` overrides of the scenario that fly those gains.
    """

    name: str
    kind: str  # the controller kind the space flies
    params: tuple[Param, ...]
    to_overrides: Callable[[dict], dict]
    start_values: dict  # the base's value of each parameter it can express

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def values(self, u) -> dict:
        """Unit-cube point ``u`` -> ``{name: value}`` (linear units)."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        return {p.name: float(10.0 ** (p.lo + ui * (p.hi - p.lo)))
                for p, ui in zip(self.params, u, strict=True)}

    def overrides(self, u) -> dict:
        return self.to_overrides(self.values(u))

    def unit(self, values: dict) -> np.ndarray:
        """``{name: value}`` -> unit-cube point (clipped into the bounds)."""
        out = []
        for p in self.params:
            v = values.get(p.name)
            if v is None or not (v > 0.0 and math.isfinite(v)):
                out.append(0.5)
            else:
                out.append(min(1.0, max(0.0, (math.log10(v) - p.lo) / (p.hi - p.lo))))
        return np.array(out)

    def start(self) -> np.ndarray:
        """Where the search starts: the base's gains (clipped into the bounds)."""
        return self.unit(self.start_values)


SPACE_NAMES = ("expert", "classic", "structured", "px4", "se3", "lqr")

_AXES5 = ("x", "y", "z", "phi", "theta")


def _cascade_space(name: str, base: str) -> RobustSpace:
    sp = CASCADE_SPACES[name]
    sc = load_scenario(base)

    def to_overrides(values: dict) -> dict:
        x = [math.log10(values[p.name]) for p in sp.params]
        gains = sp.gains(x)
        return {"controller.kind": "cascade", **{f"gains.{a}": gains[a] for a in _AXES5}}

    start: dict = {}
    if sc.controller.kind == "cascade" and not sp.structured:
        for group, axes, *_ in (("nav", ("x",)), ("alt", ("z",)), ("att", ("phi",))):
            g = getattr(sc.gains, axes[0])
            start.update({f"{group}.kp": g.kp, f"{group}.ki": g.ki, f"{group}.kd": g.kd})
            if sp.expert and g.type == "expert":
                start.update({f"{group}.eps": g.eps, f"{group}.k1": g.k[0],
                              f"{group}.C1": g.C[0]})
    return RobustSpace(name, "cascade", sp.params, to_overrides, start)


def _log(lo: float, hi: float) -> tuple[float, float]:
    return math.log10(lo), math.log10(hi)


#: the px4 space: (parameter, the PX4 names it sets, linear bounds within PX4's ranges)
PX4_SPACE = (
    ("MPC_XY_P", ("MPC_XY_P",), 0.1, 2.0),
    ("MPC_XY_VEL_P_ACC", ("MPC_XY_VEL_P_ACC",), 1.2, 5.0),
    ("MPC_XY_VEL_I_ACC", ("MPC_XY_VEL_I_ACC",), 0.01, 10.0),
    ("MPC_XY_VEL_D_ACC", ("MPC_XY_VEL_D_ACC",), 0.1, 2.0),
    ("MPC_Z_P", ("MPC_Z_P",), 0.1, 1.5),
    ("MPC_Z_VEL_P_ACC", ("MPC_Z_VEL_P_ACC",), 2.0, 15.0),
    ("MPC_Z_VEL_I_ACC", ("MPC_Z_VEL_I_ACC",), 0.2, 3.0),
    ("MC_ROLL_P", ("MC_ROLL_P", "MC_PITCH_P"), 1.0, 12.0),
    ("MC_YAW_P", ("MC_YAW_P",), 0.5, 5.0),
    ("MC_ROLLRATE_P", ("MC_ROLLRATE_P", "MC_PITCHRATE_P"), 0.01, 0.5),
    ("MC_ROLLRATE_I", ("MC_ROLLRATE_I", "MC_PITCHRATE_I"), 0.01, 2.0),
    ("MC_ROLLRATE_D", ("MC_ROLLRATE_D", "MC_PITCHRATE_D"), 1e-4, 0.01),
    ("MC_YAWRATE_P", ("MC_YAWRATE_P",), 0.05, 0.6),
)


def _px4_space(base: str) -> RobustSpace:
    sc = load_scenario(base)
    defaults = {p.name: p.default for p in PX4_PARAMS}
    given = dict(sc.controller.px4.params) if (sc.controller.kind == "px4"
                                               and sc.controller.px4) else {}
    params = tuple(Param(name, *_log(lo, hi)) for name, _, lo, hi in PX4_SPACE)
    sets = {name: names for name, names, _, _ in PX4_SPACE}

    def to_overrides(values: dict) -> dict:
        out: dict = {"controller.kind": "px4"}
        for name, v in values.items():
            for target in sets[name]:
                out[f"controller.px4.params.{target}"] = float(v)
        return out

    start = {name: float(given.get(name, defaults[name])) for name, *_ in PX4_SPACE}
    return RobustSpace("px4", "px4", params, to_overrides, start)


def _se3_space(base: str) -> RobustSpace:
    sc = load_scenario(base, {"controller.kind": "se3"})
    g = sc.controller.se3
    tilt = g.tilt_max_rad if g is not None and g.tilt_max_rad is not None else min(
        abs(v) for v in (*sc.limits.phi_d_rad, *sc.limits.theta_d_rad))
    k = sc.controller.se3_gains(sc.model_airframe, tilt, sc.known_failed_rotors)
    k3 = {n: np.broadcast_to(np.asarray(v, dtype=float), (3,)) for n, v in k.items()}
    start = {"kx_xy": k3["kx"][0], "kx_z": k3["kx"][2], "kv_xy": k3["kv"][0],
             "kv_z": k3["kv"][2], "kR_rp": k3["kR"][0], "kR_yaw": k3["kR"][2],
             "kOmega_rp": k3["kOmega"][0], "kOmega_yaw": k3["kOmega"][2]}
    params = [Param(n, math.log10(v) - 1.5, math.log10(v) + 1.5) for n, v in start.items()]
    # the integral: up to kx_xy / 2 (an integrator corner at half the position gain, per s)
    params.append(Param("ki", math.log10(start["kx_xy"]) - 4.0, math.log10(start["kx_xy"] / 2)))
    start["ki"] = float(np.max(np.asarray(g.ki if g is not None else 0.0, dtype=float)))

    def to_overrides(values: dict) -> dict:
        v = values
        return {"controller.kind": "se3",
                "controller.se3.kx": [v["kx_xy"], v["kx_xy"], v["kx_z"]],
                "controller.se3.kv": [v["kv_xy"], v["kv_xy"], v["kv_z"]],
                "controller.se3.kR": [v["kR_rp"], v["kR_rp"], v["kR_yaw"]],
                "controller.se3.kOmega": [v["kOmega_rp"], v["kOmega_rp"], v["kOmega_yaw"]],
                "controller.se3.ki": v["ki"]}

    return RobustSpace("se3", "se3", tuple(params), to_overrides, start)


def _lqr_space(base: str) -> RobustSpace:
    sc = load_scenario(base, {"controller.kind": "lqr"})
    q = sc.controller.lqr
    if q is None:
        q = LQRSpec()
    v3 = {n: np.broadcast_to(np.asarray(getattr(q, n), dtype=float), (3,))
          for n in ("q_position", "q_velocity", "q_attitude", "q_rates", "q_integral")}
    start = {"q_position_xy": v3["q_position"][0], "q_position_z": v3["q_position"][2],
             "q_velocity_xy": v3["q_velocity"][0], "q_velocity_z": v3["q_velocity"][2],
             "q_attitude_rp": v3["q_attitude"][0], "q_attitude_yaw": v3["q_attitude"][2],
             "q_rates_rp": v3["q_rates"][0], "q_rates_yaw": v3["q_rates"][2],
             "q_integral": max(float(v3["q_integral"][0]), 1e-3)}
    params = tuple(Param(n, math.log10(v) - 2.0, math.log10(v) + 2.0) for n, v in start.items())

    def to_overrides(values: dict) -> dict:
        v = values
        return {"controller.kind": "lqr",
                "controller.lqr.q_position": [v["q_position_xy"], v["q_position_xy"],
                                              v["q_position_z"]],
                "controller.lqr.q_velocity": [v["q_velocity_xy"], v["q_velocity_xy"],
                                              v["q_velocity_z"]],
                "controller.lqr.q_attitude": [v["q_attitude_rp"], v["q_attitude_rp"],
                                              v["q_attitude_yaw"]],
                "controller.lqr.q_rates": [v["q_rates_rp"], v["q_rates_rp"], v["q_rates_yaw"]],
                "controller.lqr.q_integral": v["q_integral"]}

    return RobustSpace("lqr", "lqr", params, to_overrides, start)


def parse_bounds(item: str) -> tuple[str, float, float]:
    """``NAME=LO:HI`` -> ``(name, lo, hi)`` (linear units; checked against a space later)."""
    name, sep, rng = item.partition("=")
    lo_s, sep2, hi_s = rng.partition(":")
    try:
        if not (sep and sep2 and name.strip()):
            raise ValueError
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        raise SpaceError(f"--bounds {item!r}: expected NAME=LO:HI with two numbers, e.g. "
                         "MPC_XY_P=0.5:1.5") from None
    return name.strip(), lo, hi


def _with_bounds(space: RobustSpace, bounds) -> RobustSpace:
    params = list(space.params)
    names = space.names
    for name, lo, hi in bounds:
        if name not in names:
            near = difflib.get_close_matches(name, names, n=1)
            hint = f" (did you mean {near[0]}?)" if near else ""
            raise SpaceError(f"--bounds {name}: not a parameter of the {space.name} space"
                             f"{hint}; expected one of {', '.join(names)}")
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
            raise SpaceError(f"--bounds {name}={lo:g}:{hi:g}: the range is empty or not "
                             "positive; expected 0 < LO < HI (the search is on a log scale)")
        i = names.index(name)
        params[i] = replace(params[i], lo=math.log10(lo), hi=math.log10(hi))
    return replace(space, params=tuple(params))


def robust_space(name: str, base: str, bounds=()) -> RobustSpace:
    """The space ``name`` for the base scenario ``base`` (its start and model-derived
    ranges), with the ``bounds`` (``(name, lo, hi)``, linear) applied."""
    if name not in SPACE_NAMES:
        near = difflib.get_close_matches(name, SPACE_NAMES, n=1)
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise SpaceError(f"--space {name}: unknown space{hint}; expected one of "
                         f"{', '.join(SPACE_NAMES)}")
    if name in CASCADE_SPACES:
        sp = _cascade_space(name, base)
    else:
        sp = {"px4": _px4_space, "se3": _se3_space, "lqr": _lqr_space}[name](base)
    return _with_bounds(sp, bounds)
