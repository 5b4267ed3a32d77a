"""The numba options of the per-step compiled functions: :data:`step_jit` and
:data:`step_jit_inline`.

The kernel's loop and the functions it calls every control step (the controllers' steps,
the mixer row, the RK4 steps, the sensors, the EKF) are compiled with numba's reference
counting off (``_nrt=False``).  None of them allocates, and numba otherwise increments and
decrements every array a function receives or takes out of a tuple through calls into its
runtime: a null check on a borrowed view (``kernel.borrow``), but still a call and the
register spills around it, which cost more than the arithmetic (with them the kernel ran
helix-classic at 0.43 of the reference loop's rate instead of 0.58; docs/architecture.md).
A function compiled so cannot allocate an array or use numpy's slice assignment
(``a[:] = b``): numba stops with "NRT required but not enabled"; copy with loops.  A
function that allocates keeps ``@njit(cache=True, error_model="numpy")``.

:data:`step_jit_inline` adds numba's ``forceinline``: the function is typed and lowered once,
in a library of its own, and marked ``alwaysinline``, so LLVM copies its optimised IR into
every caller. The call goes, and so do the dozens of scalar arguments numba passes for each
array. numba's ``inline="always"`` instead types and lowers the callee again at every call
site, which made the cascade 9.2 s of a cold compile. The step chain (RK4, controllers,
mixer, world, the EKF's leaves) uses it: the kernel ratio of paper-tuned went from 0.64 to
0.69-0.80 with the same compile time (docs/architecture.md, "What is inlined"). A function
that numba first compiles while it compiles one so marked may inherit ``forceinline``
(``flags.inherit_if_not_set``). That changes speed, not a result: inlining does not reorder
arithmetic.

Layer: foundation (numba only).
"""

from __future__ import annotations

from numba import njit

__all__ = ["step_jit", "step_jit_inline"]

#: ``@step_jit``: ``njit(cache=True, error_model="numpy")`` without reference counting
step_jit = njit(cache=True, error_model="numpy", _nrt=False)  # type: ignore[call-overload]

#: ``@step_jit_inline``: :data:`step_jit` that LLVM inlines into each caller (module docstring)
step_jit_inline = njit(cache=True, error_model="numpy", _nrt=False,  # type: ignore[call-overload]
                       forceinline=True)
