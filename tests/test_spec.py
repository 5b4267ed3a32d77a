"""The kernel's compile-time specialisation (``kernel.spec``): what a scenario compiles, that a
wider spec flies the same flight bit for bit, and the compile notice of a first run."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba import njit

import octopid
from octopid.control.layout import CTRL_CASCADE, CTRL_LQR, CTRL_PX4, CTRL_SE3
from octopid.kernel import batch
from octopid.kernel.sim import compile_notice, fly_bundle
from octopid.kernel.spec import FEATURES, KERNEL_ENV, KernelSpec, kernel_spec, spec_of, unless, when


def _spec(name, overrides=()):
    return spec_of(octopid.load_scenario(name, list(overrides)).compile().bundle)


def test_each_preset_compiles_only_what_it_uses():
    # paper.toml has [ground]: every preset that extends it takes off from the ground
    assert _spec("paper") == KernelSpec(CTRL_CASCADE, ground=True)
    assert _spec("paper", ["ground.enabled=false"]) == KernelSpec(CTRL_CASCADE)
    assert _spec("hover") == KernelSpec(CTRL_CASCADE, ground=True)
    assert _spec("helix-se3").controller == CTRL_SE3
    assert _spec("helix-lqr").controller == CTRL_LQR
    assert _spec("helix-px4").controller == CTRL_PX4
    rotor_out = _spec("octo-x-rotor-out")
    assert rotor_out.faults and not rotor_out.ins
    wind = _spec("paper-tuned-wind")
    assert wind.wind and not wind.faults and not wind.ins
    ins = _spec("paper-tuned-ins")
    assert ins.ins and not ins.state_sensors
    assert _spec("paper", ["airframe.motor_time_constant_s=0.05"]).lag
    assert not _spec("paper", ["ground.enabled=false"]).ground
    assert _spec("paper-tuned-noisy").state_sensors
    # the mixer: the clip mixer is in every kernel, the prioritized one only where it flies
    assert not _spec("paper").prioritized
    assert _spec("paper", ["allocation.mode='prioritized'"]).prioritized


def test_the_label_names_the_structure():
    assert KernelSpec(CTRL_CASCADE).label() == "cascade"
    assert KernelSpec(CTRL_PX4, wind=True, aero=True).label() == "px4+wind+aero"
    assert FEATURES == ("faults", "wind", "aero", "lag", "ground", "state_sensors", "ins",
                        "prioritized")


def test_a_batch_spec_is_the_union_of_its_flights():
    a = octopid.load_scenario("paper", ["timing.duration_s=0.1",
                                        "ground.enabled=false"]).compile().bundle
    b = octopid.load_scenario("paper", ["timing.duration_s=0.1", "ground.enabled=false",
                                        "airframe.motor_time_constant_s=0.03"]).compile().bundle
    assert spec_of(batch.stack_bundles([a, b])) == KernelSpec(CTRL_CASCADE, lag=True)
    assert spec_of(batch.stack_bundles([a, a])) == KernelSpec(CTRL_CASCADE)
    c = octopid.load_scenario("paper", ["timing.duration_s=0.1", "ground.enabled=false",
                                        "allocation.mode='prioritized'"]).compile().bundle
    assert spec_of(batch.stack_bundles([a, c])) == KernelSpec(CTRL_CASCADE, prioritized=True)


WIDE_CASES = [
    ("paper-tuned", ["timing.duration_s=3"]),
    pytest.param("octo-x-rotor-out", ["timing.duration_s=3", "faults.0.t_s=1.0"],
                 marks=pytest.mark.slow),
    pytest.param("paper-tuned-wind", ["timing.duration_s=3"], marks=pytest.mark.slow),
    pytest.param("paper-tuned-rtk", ["timing.duration_s=3"], marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("name", "overrides"), WIDE_CASES)
def test_a_wider_spec_flies_the_same_flight_bit_for_bit(monkeypatch, name, overrides):
    """The spec decides what is compiled, never what a flight does: a flight on its own
    minimal kernel equals the same flight on the kernel with every feature compiled (the
    one the test suite flies on, ``OCTOPID_KERNEL=wide``)."""
    b = octopid.load_scenario(name, overrides).compile().bundle
    monkeypatch.setenv(KERNEL_ENV, "minimal")
    assert kernel_spec(b) == spec_of(b)
    lg0, rows0, st0, wk0 = fly_bundle(b)
    monkeypatch.setenv(KERNEL_ENV, "wide")
    assert kernel_spec(b) == KernelSpec(spec_of(b).controller, **dict.fromkeys(FEATURES, True))
    lg1, rows1, st1, wk1 = fly_bundle(b)
    assert (rows0, st0) == (rows1, st1)
    for x, y in zip(lg0, lg1, strict=True):
        assert np.array_equal(x, y, equal_nan=True)
    assert np.array_equal(wk0.s, wk1.s)


def test_an_unknown_kernel_mode_is_refused(monkeypatch):
    b = octopid.load_scenario("hover", ["timing.duration_s=0.1"]).compile().bundle
    monkeypatch.setenv(KERNEL_ENV, "fast")
    with pytest.raises(ValueError, match="OCTOPID_KERNEL: got 'fast'; expected 'minimal' or 'wide'"):
        kernel_spec(b)


# --------------------------------------------------------------------------------------------
# the gates on a toy kernel (compiles in a second)
# --------------------------------------------------------------------------------------------


@njit(inline="always")
def _add(a, k):
    a[0] += k
    return a[0]


@njit
def _toy(spec, a):
    when(spec, "wind", _add, (a, 1.0))
    unless(spec, "wind", _add, (a, 10.0))
    return a[0]


def test_when_and_unless_compile_one_branch_per_spec():
    assert _toy(KernelSpec(CTRL_CASCADE, wind=True), np.zeros(1)) == 1.0
    assert _toy(KernelSpec(CTRL_CASCADE), np.zeros(1)) == 10.0
    assert len(_toy.signatures) == 2  # one specialisation per spec


def test_an_unknown_feature_is_a_compile_error():
    @njit
    def bad(spec, a):
        when(spec, "wnid", _add, (a, 1.0))

    with pytest.raises(Exception, match="unknown feature 'wnid'"):
        bad(KernelSpec(CTRL_CASCADE), np.zeros(1))


def test_the_notice_fires_on_a_compile_and_not_on_a_cache_load(tmp_path):
    src = tmp_path / "toymod.py"
    src.write_text(textwrap.dedent("""
        from numba import njit

        @njit(cache=True)
        def f(x):
            return x * 2.0 + 1.0
    """))
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        from octopid.kernel.sim import compile_notice
        import toymod
        calls = []
        with compile_notice(lambda: calls.append(1)) as listener:
            toymod.f(3.0)
        print(len(calls), listener.fired)
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env=env, check=True)
    second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env=env, check=True)
    assert first.stdout.split() == ["1", "True"]  # compiled: the notice, once
    assert second.stdout.split() == ["0", "False"]  # loaded from the cache: silent


def test_the_notice_is_not_called_for_a_compiled_function():
    @njit
    def g(x):
        return x + 1

    g(1)
    with compile_notice(lambda: pytest.fail("no compile expected")) as listener:
        g(2)
    assert not listener.fired
    assert importlib.util.find_spec("octopid.commands.compiling") is not None
