"""The structure a flight kernel is compiled for: :class:`KernelSpec`, and the gates that use it.

numba compiles one machine-code version of a function per tuple of argument *types*.  The
kernels (:func:`.loop.run_steps` and the batch and gym kernels that call it) take a
:class:`KernelSpec` as their first argument; its numba type (:class:`KernelSpecType`) carries
the scenario's structure -- the controller kind, how the controller senses the state, which
world features are on, which mixer.  So every structure compiles its own specialisation of
the one loop, containing only the functions that structure calls, and numba's cache keeps
each on its own key (the signature): ``octopid run paper`` compiles the cascade, the clip
mixer and the plain plant, not the EKF, the PX4 cascade, the wind, the drag or the
prioritized mixer.

The choice is made while numba types the loop, by the gates below (``numba.extending.overload``
with the spec's type in hand):

* :func:`when` ``(spec, "feature", fn, *args)`` calls ``fn(*args)`` when the feature is on and
  compiles to nothing (the value ``False``) when it is off; :func:`unless` the other way round;
* :func:`control_law` calls the spec's controller kind (``control.dispatch.STEP_OF_KIND``).

There is still one implementation of every numeric function: the gates choose which are
called, they copy none.  A feature the spec turns off is never typed or compiled, so it
cannot change a flight that does not use it (and the flight is bit-identical to the
unspecialised loop: the same functions run in the same order).

Layer: kernel.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields

import numpy as np
from numba import types
from numba.extending import NativeValue, models, overload, register_model, typeof_impl, unbox

from ..control.dispatch import CONTROLLER_NAMES, STEP_OF_KIND
from ..vehicle.allocation import MODES
from ..vehicle.plant import P_MOTOR_DYN
from ..world.aero import AE_ON

MODE_PRIORITIZED = MODES["prioritized"]

__all__ = ["KernelSpec", "KernelSpecType", "spec_of", "kernel_spec", "KERNEL_ENV", "when", "unless",
           "control_law", "FEATURES"]


@dataclass(frozen=True)
class KernelSpec:
    """What a flight's kernel must be able to do, read off its bundle (:func:`spec_of`).

    A structural fact, not a value: two flights with the same spec share one compiled kernel
    whatever their numbers (gains, masses, seeds, wind speeds).
    """

    controller: int  #: ``control.layout.CTRL_*``
    faults: bool = False  #: rotor faults scheduled (``world.faults``)
    wind: bool = False  #: a wind field (``world.wind``)
    aero: bool = False  #: drag (``world.aero``)
    lag: bool = False  #: motor dynamics: a lag or an acceleration limit (``P_MOTOR_DYN``)
    ground: bool = False  #: a ground plane (``world.ground``)
    state_sensors: bool = False  #: ``[sensors] kind = "state"``: a noisy copy of the state
    ins: bool = False  #: the sensor suite and the EKF (``kernel.ins``)
    prioritized: bool = False  #: the prioritized mixer (``allocation.mode = "prioritized"``)

    def label(self) -> str:
        """Short, stable text naming the structure, e.g. ``cascade+wind+aero``."""
        on = [f.name for f in fields(self) if f.name != "controller" and getattr(self, f.name)]
        return "+".join([CONTROLLER_NAMES.get(self.controller, str(self.controller)), *on])


#: the switchable features of :class:`KernelSpec` (the names :func:`when` accepts)
FEATURES = tuple(f.name for f in fields(KernelSpec) if f.name != "controller")


def spec_of(b) -> KernelSpec:
    """The :class:`KernelSpec` of a :class:`~.bundle.Bundle`, or of a ``batch.StackedBundle``
    (the union over its flights: a feature is on if any flight has it; one controller kind).

    A spec covers every flight whose features it has on: the kernel still checks each flight's
    own data at run time (an empty wind vector, a zero motor time constant), the spec only
    decides what is compiled.
    """
    if np.ndim(b.ctrl_kind) == 0 and b.plant.ndim == 1:  # one flight: no array reductions
        controller = int(b.ctrl_kind)
        n_faults = b.faults.shape[0]
        aero_on = b.aero.shape[0] > AE_ON and bool(b.aero[AE_ON] != 0.0)
        lag = bool(b.plant[P_MOTOR_DYN] != 0.0)
        prioritized = int(b.alloc_mode) == MODE_PRIORITIZED
    else:  # a stacked batch: the union over its flights
        aero = np.atleast_2d(b.aero)
        plant = np.atleast_2d(b.plant)
        kinds = np.unique(np.asarray(b.ctrl_kind))
        if kinds.size != 1:
            raise ValueError(f"kernel.spec.spec_of: the flights of a batch share one controller "
                             f"kind; got {sorted(int(k) for k in kinds)}")
        controller = int(kinds[0])
        stacked = plant.shape[0] > 1 or np.ndim(b.ctrl_kind) > 0
        n_faults = b.faults.shape[1] if stacked else b.faults.shape[0]
        aero_on = aero.shape[1] > AE_ON and bool(np.any(aero[:, AE_ON] != 0.0))
        lag = bool(np.any(plant[:, P_MOTOR_DYN] != 0.0))
        prioritized = bool(np.any(np.asarray(b.alloc_mode) == MODE_PRIORITIZED))
    return KernelSpec(
        controller=controller,
        faults=n_faults > 0,
        wind=b.wind.shape[-1] > 0,
        aero=aero_on,
        lag=lag,
        ground=b.ground.shape[-1] > 0,
        state_sensors=b.sensors.shape[-1] > 0,
        ins=b.ins.shape[-1] > 0,
        prioritized=prioritized,
    )


#: environment variable: ``wide`` compiles one kernel per controller kind with every feature
#: (the test suite's choice, docs/architecture.md); unset or ``minimal``: :func:`spec_of`
KERNEL_ENV = "OCTOPID_KERNEL"


def kernel_spec(b) -> KernelSpec:
    """The spec the kernels compile a flight for: :func:`spec_of` (only what it uses), or with
    ``OCTOPID_KERNEL=wide`` every feature on for the flight's controller kind.

    A wider spec flies the same flight bit for bit (the flight's own data decide what runs;
    ``tests/test_spec.py``); it trades a larger kernel for fewer of them, which is what a
    process flying many structures once each (the test suite) wants.
    """
    spec = spec_of(b)
    mode = os.environ.get(KERNEL_ENV, "minimal")
    if mode == "wide":
        return KernelSpec(spec.controller, **{name: True for name in FEATURES})
    if mode != "minimal":
        raise ValueError(f"{KERNEL_ENV}: got {mode!r}; expected 'minimal' or 'wide'")
    return spec


class KernelSpecType(types.Type):
    """The numba type of a :class:`KernelSpec`: the spec itself is the type's key."""

    def __init__(self, spec: KernelSpec):
        self.spec = spec
        super().__init__(name=f"KernelSpec({spec.label()})")


@typeof_impl.register(KernelSpec)
def _typeof_spec(val, c):
    return KernelSpecType(val)


# the value carries nothing at run time (everything is in the type): an opaque null pointer
register_model(KernelSpecType)(models.OpaqueModel)


@unbox(KernelSpecType)
def _unbox_spec(typ, obj, c):
    return NativeValue(c.context.get_dummy_value())


_ARGS = ("s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts, u_out, gamma_out, "
         "att_ref_out")


def when(spec, feature, fn, args):  # pragma: no cover - replaced by the overload in compiled code
    """``fn(*args)`` if ``spec`` has ``feature`` on, else ``False`` (nothing compiled).

    ``args`` is a tuple (numba's inliner takes no ``*args``).
    """
    return fn(*args) if getattr(spec, feature) else False


def unless(spec, feature, fn, args):  # pragma: no cover - replaced by the overload
    """``fn(*args)`` if ``spec`` has ``feature`` off, else ``False`` (nothing compiled)."""
    return False if getattr(spec, feature) else fn(*args)


def _calling(fn, n_args: int, on: bool):
    """The implementation of a gate: ``fn(a0, ..., a_{n-1})`` when ``on``, else ``False``.

    The function is bound as a global of the generated implementation, so a callee declared
    ``inline="always"`` is inlined into the loop as it was before the gates (a call through
    the argument would be a real call).
    """
    if not on:
        def off(spec, feature, fn, args):
            return False
        return off
    names = ", ".join(f"a{j}" for j in range(n_args))
    scope = {"_fn": fn.dispatcher}
    exec(f"def impl(spec, feature, fn, args):\n    {names}, = args\n"  # noqa: S102
         f"    return _fn({names})\n", scope)
    return scope["impl"]


def _gate(spec, feature, fn, args, on_when: bool):
    if not isinstance(spec, KernelSpecType) or not isinstance(feature, types.StringLiteral):
        return None
    name = feature.literal_value
    if name not in FEATURES:
        raise ValueError(f"kernel.spec: unknown feature {name!r}; one of {FEATURES}")
    return _calling(fn, len(args), bool(getattr(spec.spec, name)) == on_when)


@overload(when, inline="always", prefer_literal=True)
def _ov_when(spec, feature, fn, args):
    return _gate(spec, feature, fn, args, True)


@overload(unless, inline="always", prefer_literal=True)
def _ov_unless(spec, feature, fn, args):
    return _gate(spec, feature, fn, args, False)


def control_law(spec, s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts, u_out,
                gamma_out, att_ref_out):  # pragma: no cover - replaced by the overload
    """The spec's controller kind, ``STEP_OF_KIND[spec.controller](s, ..., att_ref_out)``."""
    return STEP_OF_KIND[spec.controller](s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g,
                                         model, ts, u_out, gamma_out, att_ref_out)


@overload(control_law, inline="always")
def _ov_control_law(spec, s, ref, par, st, lim, ff, ctrl, cst, model_mass, model_g, model, ts,
                    u_out, gamma_out, att_ref_out):
    if not isinstance(spec, KernelSpecType):
        return None
    scope = {"_step": STEP_OF_KIND[spec.spec.controller]}
    exec(f"def impl(spec, {_ARGS}):\n    return _step({_ARGS})\n", scope)  # noqa: S102
    return scope["impl"]
