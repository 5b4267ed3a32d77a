"""Fuzzing (issue 11, item 6; issue 21, item 8): every generated scenario table, scenario
file, ``--set`` string and ``--vary`` string gives either a result (for ``--vary``, a study
plan) or one clean error, and every gym action or reset either steps or raises one
``ValueError`` naming the argument.

In-process (the bulk): ``load_scenario`` either returns a scenario whose ``compile()``,
``octopid check`` analysis and a short flight with its metrics all work, or raises one
one-line :class:`ScenarioError`.  Nothing else may escape.  In subprocesses (a few cases):
``octopid run`` / ``octopid check`` exit 0, 1 or 3 with output, or 2 with exactly one
``octopid: error:`` line, and never print a traceback.

Derandomized (the same examples every run) and bounded: about a minute on two cores.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import octopid
from octopid.analysis.check import run_check
from octopid.metrics import compute_metrics
from octopid.scenario import ScenarioError, load_scenario
from octopid.scenario.fly import simulate
from octopid.study.engine import StudySpec, make_plan
from octopid.study.sampling import parse_vary

PRESETS = ["paper-tuned", "hover", "waypoints", "paper-classic"]
SRC = Path(octopid.__file__).resolve().parents[1]


def _leaves(preset: str) -> dict:
    """``{dotted key: value}`` of every value (and table) of a preset, extends resolved."""
    from octopid.scenario.load import _load_raw

    raw, _ = _load_raw(preset)
    out = {}
    stack = [("", raw)]
    while stack:
        prefix, node = stack.pop()
        for k, v in node.items():
            key = f"{prefix}.{k}" if prefix else k
            out[key] = v
            if isinstance(v, dict):
                stack.append((key, v))
    return out


LEAVES = {p: _leaves(p) for p in PRESETS}


def _leaf_keys() -> list[str]:
    """Every dotted key the presets use, the tables themselves, and a few that do not exist."""
    keys = {k for leaves in LEAVES.values() for k in leaves}
    return sorted(keys | {"airframe.bogus", "nonsense", "gains.q.kp", "trajectory.kind",
                          "gains.x.type", "airframe.failed_rotors", "extends"})


KEYS = _leaf_keys()

SPECIAL_STRINGS = ["pi/10", "-2*pi/3", "pi/0", "pi/1e999", "1e-400*pi", "pi", "inf", "nan",
                   "helix", "hover", "step", "waypoints", "figure-eight", "expert", "classic",
                   "octo-x", "coax-x8", "paper", "prioritized", "clip", "measurement",
                   "conditional", "first", "grouped", "", " ", "\u00e9", "a\nb"]
SPECIAL_NUMBERS = [0, 1, -1, 2, 3, 8, 1000, 1001, 10**400, -(10**30), 0.0, -0.0, 1e-400, 5e-324,
                   1e-12, 1e12, 1e13, 1e300, 1e308, float("inf"), float("-inf"), float("nan"),
                   0.001, 0.5, 60.0, 100.0, 3700.0]

scalars = st.one_of(
    st.booleans(),
    st.sampled_from(SPECIAL_NUMBERS),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-100, max_value=100),
    st.sampled_from(SPECIAL_STRINGS),
    st.text(max_size=12),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=6),
                            st.dictionaries(st.sampled_from(KEYS + ["kind", "type", "kp"]),
                                            inner, max_size=4)),
    max_leaves=12,
)

value_texts = st.one_of(
    st.sampled_from(["1", "-1", "1e999", "1e-400", "1" + "0" * 400, "[1,2,3]", "[1,2]", "true",
                     '"pi/10"', "pi/10", "[-inf, inf]", "{c_T=8e-5}", "{kind=\"hover\"}",
                     "[[1,2,3],[4,5,6]]", "[" * 60 + "]" * 60, "nan", "inf", '"abc"', "abc",
                     "", "=", "1\n2", "[1,", "{", "0x10", "1_000", "2024-01-01"]),
    st.text(max_size=16),
)
set_strings = st.one_of(
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from(KEYS), value_texts),
    st.builds(lambda k, v: f"{k}={v}", st.text(max_size=10), value_texts),
    st.text(max_size=30),
)


FACTORS = [0.0, -1.0, 0.5, 2.0, 10.0, 1e-3, 1e3, 1e6, 1e-6, 1.0000001]


def near(v):
    """Values a user might plausibly write instead of ``v`` (most stay valid), plus noise."""
    if isinstance(v, bool):
        base = st.sampled_from([not v, v, 0, "yes"])
    elif isinstance(v, int | float):
        base = st.one_of(st.sampled_from(FACTORS).map(lambda f: v * f),
                         st.sampled_from(FACTORS).map(lambda f: int(v * f)),
                         st.floats(min_value=-abs(v) * 3 - 1, max_value=abs(v) * 3 + 1),
                         st.sampled_from(SPECIAL_NUMBERS))
    elif isinstance(v, str):
        base = st.sampled_from([v, *SPECIAL_STRINGS])
    elif isinstance(v, list) and v and all(not isinstance(u, list | dict) for u in v):
        base = st.one_of(
            st.tuples(*[near(u) for u in v]).map(list),
            st.lists(scalars, max_size=len(v) + 2),
            st.integers(0, len(v) - 1).flatmap(
                lambda i: near(v[i]).map(lambda x: [*v[:i], x, *v[i + 1:]])))
    elif isinstance(v, list):
        base = st.lists(values, max_size=len(v) + 1)
    else:  # a table
        base = st.dictionaries(st.sampled_from(sorted(v) + ["kind", "type", "bogus"]),
                               values, max_size=3)
    return st.one_of(base, base, base, base, base, values)  # mostly plausible, sometimes any


@st.composite
def preset_and_overrides(draw):
    preset = draw(st.sampled_from(PRESETS))
    leaves = LEAVES[preset]
    ov = {}
    for _ in range(draw(st.integers(1, 4))):
        key = draw(st.sampled_from(sorted(leaves) + KEYS[:5]))
        ov[key] = draw(near(leaves.get(key, 1.0)))
    return preset, ov


def toml_literal(v) -> str:
    """How a user would type ``v`` after ``--set key=`` (TOML, or Python's repr of odd floats)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {"inf": "inf", "-inf": "-inf", "nan": "nan"}.get(repr(v), repr(v))
    if isinstance(v, int):
        return str(v) if abs(v) < 10**500 else "1"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(u) for u in v) + "]"
    return "{" + ", ".join(f"{k} = {toml_literal(u)}" for k, u in v.items()
                           if "." not in k) + "}"


@st.composite
def preset_and_set_strings(draw):
    preset = draw(st.sampled_from(PRESETS))
    leaves = LEAVES[preset]
    items = []
    for _ in range(draw(st.integers(1, 3))):
        if draw(st.booleans()):
            items.append(draw(set_strings))
        else:
            key = draw(st.sampled_from(sorted(leaves)))
            items.append(f"{key}={toml_literal(draw(near(leaves[key])))}")
    return preset, items


def _fly_briefly(sc, preset, ov):
    """A validated scenario: compile, check, and fly 20 control periods with metrics."""
    sc.compile()
    run_check(sc)
    n = 20 * sc.timing.ts_s
    short = load_scenario(preset, [*ov, ("timing.duration_s", n)]) if isinstance(ov, list) \
        else load_scenario(preset, {**ov, "timing.duration_s": n})
    result = simulate(short)
    compute_metrics(result)


def _either_result_or_one_error(preset, ov):
    try:
        sc = load_scenario(preset, ov)
    except ScenarioError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, repr(msg)
        return
    try:
        _fly_briefly(sc, preset, ov)
    except ScenarioError as exc:  # the shortened duration itself may be refused
        assert "timing" in str(exc) and "\n" not in str(exc), str(exc)


def fuzz(n: int) -> settings:
    """Derandomized, no example database, no deadline: ``n`` examples, the same every run."""
    return settings(max_examples=n, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


@fuzz(500)
@given(case=preset_and_overrides())
@pytest.mark.slow
def test_fuzz_scenario_tables(case):
    _either_result_or_one_error(*case)


@fuzz(400)
@given(case=preset_and_set_strings())
@pytest.mark.slow
def test_fuzz_set_strings(case):
    _either_result_or_one_error(*case)


@fuzz(150)
@given(case=preset_and_overrides())
def test_fuzz_scenario_files(case):
    preset, ov = case
    import tomli_w

    from octopid.scenario import apply_overrides

    try:
        table = apply_overrides({}, ov)
        text = f'extends = "{preset}"\n' + tomli_w.dumps(table)
    except (ScenarioError, TypeError, ValueError):
        return  # not expressible as TOML (tomli_w refuses it)
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "fuzz.toml"
        f.write_text(text, encoding="utf-8")
        try:
            sc = load_scenario(f)
        except ScenarioError as exc:
            assert "\n" not in str(exc) and str(exc).startswith("fuzz.toml: "), str(exc)
            return
        sc.compile()
        run_check(sc)


# --------------------------------------------------------------------------------------------
# --vary strings: a study plan (sampled and validated, nothing flown) or one clean error
# --------------------------------------------------------------------------------------------

VARY_KEYS = ["airframe.mass_kg", "gains.x.kp", "gains.x.C.0", "timing.ts_s", "seed",
             "wind.mean_m_s.0", "initial.position_m.2", "airframe.failed_rotors.0",
             "limits.thrust_N.1", "airframe.layout", "trajectory.kind", "nonsense", "gains.x",
             "airframe.mass_kg.0", "", " ", "a..b"]
VARY_ARGS = ["0", "1", "-1", "2", "8", "9.6", "0.5", "1e-3", "1e-12", "1e12", "1e308", "1e999",
             "-1e999", "1e-400", "nan", "inf", "-inf", "1" + "0" * 400, "-" + "1" + "0" * 30,
             str(2**63), str(2**64 + 1), "pi/10", "true", '"a"', "", " ", "abc", "0x10", "1_0",
             "[1, 2]", "("]
vary_args = st.one_of(st.sampled_from(VARY_ARGS), st.sampled_from(VARY_ARGS),
                     st.floats().map(repr), st.integers(-10**6, 10**6).map(str),
                     st.integers(-10**500, 10**500).map(str))
VARY_NAMES = ["normal", "uniform", "loguniform", "choice", "int"]
vary_calls = st.builds(lambda k, name, args: f"{k}={name}({', '.join(args)})",
                       st.one_of(st.sampled_from(VARY_KEYS[:8]), st.sampled_from(VARY_KEYS)),
                       st.one_of(st.sampled_from(VARY_NAMES),
                                 st.sampled_from([*VARY_NAMES, "INT", "beta", ""])),
                       st.one_of(st.lists(vary_args, min_size=1, max_size=3),
                                 st.lists(vary_args, max_size=5)))
vary_strings = st.one_of(
    vary_calls, vary_calls, vary_calls, vary_calls,  # mostly well-formed calls
    st.builds(lambda k, t: f"{k}={t}", st.sampled_from(VARY_KEYS), st.text(max_size=20)),
    st.text(max_size=30),
)


@fuzz(400)
@given(items=st.lists(vary_strings, min_size=1, max_size=2),
       preset=st.sampled_from(["hover", "paper-tuned"]), runs=st.sampled_from([1, 3, 17]))
def test_fuzz_vary_strings(items, preset, runs):
    try:
        vary = tuple(parse_vary(s) for s in items)
        make_plan(StudySpec(arms={"run": preset}, runs=runs, vary=vary,
                            overrides=("timing.duration_s=0.02",)))
    except ValueError as exc:  # DistError, StudyError, ScenarioError
        msg = str(exc)
        assert msg and "\n" not in msg, repr(msg)


# --------------------------------------------------------------------------------------------
# gym: actions and reset options
# --------------------------------------------------------------------------------------------

ACTION_DTYPES = [np.float32, np.float64, np.int64, np.uint8, np.bool_, np.complex128,
                 np.float16]
actions = st.one_of(
    hnp.arrays(st.sampled_from(ACTION_DTYPES),
               st.sampled_from([(4,), (4,), (4,), (2, 2), (1, 4), (4, 1), (3,), (5,), (), (0,)])),
    st.lists(st.one_of(st.floats(), st.integers(-10**20, 10**20), st.booleans(),
                       st.complex_numbers(), st.text(max_size=3), st.none()),
             min_size=0, max_size=6),
    st.lists(st.lists(st.floats(-2, 2), max_size=4), max_size=3),
    st.dictionaries(st.text(max_size=3), st.floats(), max_size=2),
    st.sampled_from([None, "wrench", 0.5, b"\x00" * 32, object()]),
)
states = st.one_of(
    hnp.arrays(np.float64, st.sampled_from([(12,), (12,), (11,), (13,), (3, 4)]),
               elements=st.one_of(st.floats(), st.sampled_from([0.0, 1e6, 1e7, 1.5707, 1.58]))),
    st.lists(st.one_of(st.floats(), st.integers(-10**30, 10**30), st.text(max_size=2)),
             min_size=12, max_size=12),
)


@pytest.fixture(scope="module")
def gym_env():
    import octopid.gym as og

    return og.OctopidEnv("hover", ["timing.duration_s=0.05"], action_repeat=5)


@fuzz(400)
@given(batch=st.lists(actions, min_size=1, max_size=4), seed=st.integers(0, 3))
def test_fuzz_gym_actions(gym_env, batch, seed):
    gym_env.reset(seed=seed)
    ended = False
    for a in batch:
        if ended:
            with pytest.raises(gymnasium.error.ResetNeeded):
                gym_env.step(np.zeros(4))
            gym_env.reset(seed=seed)
        try:
            obs, r, term, trunc, info = gym_env.step(a)
        except ValueError as exc:
            assert str(exc).startswith("action: ") and "\n" not in str(exc), str(exc)
            continue
        raw = np.asarray(a)
        assert raw.shape == (4,) and raw.dtype.kind in "iuf" and np.all(np.isfinite(raw))
        assert obs.shape == (19,) and np.all(np.isfinite(obs)) and np.isfinite(r)
        ended = term or trunc


@fuzz(200)
@given(state=states, scenario_seed=st.sampled_from([None, True, False, 1, "yes"]))
def test_fuzz_gym_reset_options(gym_env, state, scenario_seed):
    options = {"state": state}
    if scenario_seed is not None:
        options["scenario_seed"] = scenario_seed
    try:
        obs, _ = gym_env.reset(seed=0, options=options)
    except ValueError as exc:
        assert str(exc).startswith("options") and "\n" not in str(exc), str(exc)
        return
    x0 = np.asarray(state, dtype=float)
    assert np.all(np.isfinite(obs)) and np.max(np.abs(x0[[0, 1, 2, 3, 4, 5, 9, 10, 11]])) <= 1e6
    _, r, *_ = gym_env.step(np.zeros(4))
    assert np.isfinite(r)


# --------------------------------------------------------------------------------------------
# a few cases through the real command line
# --------------------------------------------------------------------------------------------


def _cli(args, cwd):
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join(p for p in (str(SRC), e.get("PYTHONPATH", "")) if p)
    e["COLUMNS"] = "200"
    return subprocess.run([sys.executable, "-m", "octopid.cli", *args], cwd=cwd, env=e,
                          capture_output=True, text=True, timeout=300)


@fuzz(8)
@given(command=st.sampled_from(["run", "check"]), case=preset_and_set_strings())
@pytest.mark.slow
def test_fuzz_cli(command, case):
    preset, items = case
    items = [t for t in items if "\x00" not in t]  # an argument cannot hold a NUL byte
    with tempfile.TemporaryDirectory() as d:
        args = [command, preset, *[a for s in items for a in ("--set", s)],
                "--memory-budget", "1G"]
        if command == "run":
            args += ["--no-plots", "--out", "o"]
        p = _cli(args, d)
    assert "Traceback" not in p.stdout + p.stderr, p.stderr
    assert p.returncode in (0, 1, 2, 3), (p.returncode, p.stderr)
    if p.returncode == 2:
        lines = p.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("octopid: error: "), p.stderr
    else:
        assert p.stdout, p.stderr
        assert all(ln.startswith("octopid: warning: ") for ln in p.stderr.splitlines()), p.stderr


@pytest.mark.parametrize("args", [
    ["run", "paper-tuned", "--set", "airframe.mass_kg=1" + "0" * 400],
    ["check", "paper-tuned", "--set", "gains.x.kp=1e308"],
    ["run", "hover", "--set", "a=" + "[" * 3000 + "]" * 3000],
    ["run", "hover", "--set", "airframe.mass_kg=8\ngains.x.kp=1000"],
    ["check", "hover", "--set", "timing.ts_s=1e-12"],
])
def test_cli_concrete_bad_inputs(tmp_path, args):
    p = _cli(args, tmp_path)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("octopid: error: "), p.stderr
    assert list(tmp_path.iterdir()) == []
