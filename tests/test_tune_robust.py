"""``octopid tune --robust`` (issue 18, items 5 and 7): the objective against its definition,
the candidates' bundles against a full compile, determinism for a seed (and across
threads), the objective recomputed from ``flights.parquet``, resume, and every bad input
refused with one line before any flight.

The searches here are tiny (a few flights of 3 s, a budget of one or two generations): they
test the machinery, not the quality of a tuning (docs/controllers.md has that, with the
commands that produce it).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from conftest import RESULT_ARRAYS  # noqa: F401 - the shared conftest (OCTOPID_KERNEL)
from octopid.scenario.core import load_scenario
from octopid.study.engine import StudyError, compile_flight
from octopid.study.robust import (
    J_INVALID,
    RobustSpec,
    Trainer,
    cvar,
    flight_scores,
    objective_terms,
    tune_robust,
)
from octopid.study.sampling import parse_vary
from octopid.study.tune_spaces import SpaceError, robust_space
from test_cli import env, no_traceback

CLI = [sys.executable, "-m", "octopid.cli"]

VARY = ("airframe.mass_kg=uniform(7.5,8.8)", "initial.position_m.0=uniform(-0.3,0.3)")
SETS = ("timing.duration_s=3", "model.mass_kg=8.0")


def spec(space="px4", runs=3, budget=8, popsize=4, seed=3, optimizer="cma", **kw):
    return RobustSpec(base="paper-motors", space=space, vary=tuple(parse_vary(v) for v in VARY),
                      overrides=SETS, runs=runs, budget=budget, popsize=popsize, seed=seed,
                      optimizer=optimizer, warmup_s=1.0, **kw)


# ------------------------------------------------------------------------- the objective
def test_scores_follow_the_definition():
    L, T = 0.5, 30.0
    passed = np.array([True, False, False, False, False])
    flown = np.array([True, True, True, False, False])
    rms = np.array([0.1, 0.3, 20.0, np.nan, np.nan])
    t_end = np.array([30.0, 30.0, 30.0, 15.0, 0.0])
    s = flight_scores(passed, flown, rms, t_end, T, L)
    # passed: rms/L; failed, flown: clipped into [1, 10]; diverged: 10 + 10 (1 - t_end/T)
    np.testing.assert_allclose(s, [0.2, 1.0, 10.0, 15.0, 20.0])
    assert cvar(np.arange(20.0)) == pytest.approx((19 + 18) / 2)  # worst ceil(0.1 * 20) = 2
    assert cvar(np.arange(5.0)) == 4.0  # at least one flight


def test_objective_counts_every_flight():
    crit = {"rms_error_m": 0.5, "max_error_m": 2.0, "max_tilt_deg": 45.0}
    df = pd.DataFrame({"mission": ["pass"] * 8 + ["fail"] * 2,
                       "status": ["ok"] * 9 + ["crashed"],
                       "rms_3d_m": [0.05] * 8 + [0.9, np.nan],
                       "t_end_s": [30.0] * 9 + [6.0]})
    t = objective_terms(df, crit, 30.0)
    assert t["failure_rate"] == pytest.approx(0.2)
    # the worst ceil(0.1 * 10) = 1 flight: the crash, 10 + 10 * (1 - 6 / 30) = 18
    assert t["cvar90_score"] == pytest.approx(18.0)
    assert t["J"] == pytest.approx(0.2 + 18.0)
    assert (t["failed"], t["diverged"]) == (2, 1)
    df.loc[:, "t_end_s"] = 30.0
    df.loc[9, "status"] = "ok"  # the crash flown to its end instead: the failed 0.9 m and NaN
    t = objective_terms(pd.concat([df, df]), crit, 30.0)  # 20 flights: the worst 2
    assert t["cvar90_score"] == pytest.approx(10.0)  # NaN RMS: 10 (clipped)
    assert (t["failed"], t["diverged"]) == (4, 0)


# ------------------------------------------------------------------------- spaces and bundles
@pytest.mark.parametrize("space", ["expert", "classic", "structured", "px4", "se3", "lqr"])
def test_candidate_bundles_equal_a_full_compile(space):
    """The candidate is compiled once and its fields put into the flights that do not vary
    them: every flight's bundle is the one a full compile of that flight gives."""
    tr = Trainer(spec(space, runs=4))
    rng = np.random.default_rng(0)
    for u in (tr.space.start(), rng.uniform(size=len(tr.space.params))):
        ov = tr.space.overrides(u)
        fast = tr._bundles(ov)
        for i, b in enumerate(fast):
            full = compile_flight(tr.arm.raw, tr.arm.source, {**tr.flight_ov[i], **ov}).bundle
            for f in b._fields:
                np.testing.assert_array_equal(getattr(b, f), getattr(full, f), err_msg=f)


def test_spaces_start_from_the_base_gains():
    px4 = robust_space("px4", "paper-motors")
    assert px4.values(px4.start())["MPC_XY_P"] == pytest.approx(0.95)  # PX4's default
    ex = robust_space("expert", "paper-motors")
    g = load_scenario("paper-motors").gains
    assert ex.values(ex.start())["att.kp"] == pytest.approx(g.phi.kp)
    ov = ex.overrides(ex.start())
    assert ov["gains.phi"]["kd"] == pytest.approx(g.phi.kd)


# ------------------------------------------------------------------------- the search
@pytest.mark.parametrize("optimizer", ["cma", "de"])
def test_deterministic_for_a_seed_and_any_threads(optimizer):
    kw = dict(budget=8 if optimizer == "cma" else 26, optimizer=optimizer)
    a = tune_robust(Trainer(spec(**kw), threads=1))
    b = tune_robust(Trainer(spec(**kw), threads=2))
    assert a.best["J"] == b.best["J"]
    np.testing.assert_array_equal(a.best_u, b.best_u)
    assert a.history == b.history
    assert a.overrides == b.overrides
    assert a.evaluations == kw["budget"] if optimizer == "cma" else a.evaluations >= 26
    c = tune_robust(Trainer(spec(seed=4, **kw), threads=2))
    assert not np.array_equal(a.best_u, c.best_u)


def test_resume_replays_from_the_log():
    logged = []
    a = tune_robust(Trainer(spec(budget=8)), log=logged.append)
    cache = {r["u"]: {k: v for k, v in r.items() if k not in ("u", "x")} for r in logged}
    b = tune_robust(Trainer(spec(budget=8)), cache=cache)
    assert b.flown == 0 and b.evaluations == 8
    np.testing.assert_array_equal(a.best_u, b.best_u)
    assert a.final == b.final


# ------------------------------------------------------------------------- the command
def cli(*args, cwd):
    return subprocess.run([*CLI, *map(str, args)], cwd=cwd, env=env(), capture_output=True,
                          text=True, timeout=600)


def robust_args(out, *extra):
    args = ["tune", "--robust", "--space", "px4", "--base", "paper-motors", "--runs", "3",
            "--budget", "8", "--popsize", "4", "--warmup", "1", "--out", out]
    for v in VARY:
        args += ["--vary", v]
    for s in SETS:
        args += ["--set", s]
    return [*args, *extra]


@pytest.mark.slow
def test_cli_writes_a_preset_and_its_objective_recomputes_from_flights_parquet(tmp_path):
    out = tmp_path / "t"
    p = cli(*robust_args(out, "--name", "px4-test"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    no_traceback(p)
    assert sorted(x.name for x in out.iterdir()) == [
        "evaluations.jsonl", "flights.parquet", "px4-test.toml", "tune.json"]
    doc = json.loads((out / "tune.json").read_text())
    assert doc["status"] == "complete" and doc["evaluations"] == 8
    df = pd.read_parquet(out / "flights.parquet")
    assert len(df) == 3 and set(df["mission"]) <= {"pass", "fail"}
    # J recomputed here from its definition (module docstring of octopid.study.robust)
    L, T = doc["criterion"]["rms_error_m"], doc["training_duration_s"]
    passed = (df["mission"] == "pass").to_numpy()
    s = np.where(df["status"] == "ok",
                 np.where(passed, df["rms_3d_m"] / L, np.clip(df["rms_3d_m"] / L, 1, 10)),
                 10 + 10 * (1 - df["t_end_s"] / T))
    worst = np.sort(s)[-math.ceil(0.1 * len(s)):]
    assert doc["preset"]["J"] == pytest.approx(np.mean(~passed) + worst.mean(), rel=1e-12)
    # the preset flies what flights.parquet flew: flight 0 again through load_scenario
    sc = load_scenario(out / "px4-test.toml", [*SETS, *(f"{k}={float(df[k][0])!r}" for k in (
        "airframe.mass_kg", "initial.position_m.0")), f"seed={int(df['seed'][0])}"])
    assert sc.controller.kind == "px4"
    assert sc.controller.px4.params == {k.split(".")[-1]: v for k, v in
                                        doc["preset"]["overrides"].items() if "params" in k}
    # the same command again with --resume: nothing new is flown, the same preset
    before = (out / "px4-test.toml").read_text().splitlines()[2:]
    p = cli(*robust_args(out, "--name", "px4-test", "--resume"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "8 from the log" in p.stdout
    assert json.loads((out / "tune.json").read_text())["flown"] == 0
    assert (out / "px4-test.toml").read_text().splitlines()[2:] == before
    # another tuning into the folder: refused without --force
    p = cli(*robust_args(out, "--name", "px4-test", "--seed", "9"), cwd=tmp_path)
    assert p.returncode == 2 and "holds another tuning" in p.stderr


@pytest.mark.parametrize("extra, expected", [
    (["--space", "px5"], "--space px5: unknown space (did you mean px4?)"),
    (["--bounds", "MPC_XY_PP=0.5:1"], "not a parameter of the px4 space (did you mean MPC_XY_P?)"),
    (["--bounds", "MPC_XY_P=1:0.5"], "the range is empty or not positive"),
    (["--bounds", "MPC_XY_P"], "expected NAME=LO:HI"),
    (["--vary", "airframe.mass_kg=uniform(40,50)"], "every training flight is infeasible"),
    (["--vary", "controller.px4.params.MPC_XY_P=uniform(0.5,1)"], "a gain the px4 space searches"),
    (["--set", "controller.px4.params.MPC_XY_PP=1"], "did you mean 'MPC_XY_P'"),
    (["--budget", "2"], "--budget 2: expected at least one generation"),
    (["--optimizer", "nelder"], "--optimizer nelder: expected one of cma, de"),
    (["--generations", "3"], "--generations: not an option of --robust"),
    (["--resume"], "holds no tuning of these options to continue"),
])
def test_bad_input_is_one_line_before_any_flight(tmp_path, extra, expected):
    args = robust_args(tmp_path / "t", *extra)
    if extra[0] == "--space":
        args[args.index("px4")] = extra[1]
        args = args[:-2]
    if extra[0] == "--vary" and "mass" in extra[1]:
        args = [a for a in args if a != "airframe.mass_kg=uniform(7.5,8.8)"]
        args.remove("--vary")
    p = cli(*args, cwd=tmp_path)
    assert p.returncode == 2, (p.returncode, p.stderr)
    no_traceback(p)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("octopid: error:"), p.stderr
    assert expected in lines[0], lines[0]
    assert not (tmp_path / "t").exists()


def test_robust_options_need_robust(tmp_path):
    p = cli("tune", "--vary", "airframe.mass_kg=uniform(7,9)", cwd=tmp_path)
    assert p.returncode == 2 and "--vary: an option of --robust" in p.stderr


def test_invalid_candidate_scores_worst():
    tr = Trainer(spec("lqr"))
    bad = {"controller.kind": "lqr", "controller.lqr.q_position": [-1.0, 1.0, 1.0]}
    [table] = tr.fly([bad])
    assert table is None
    assert tr.terms([None])[0]["J"] == J_INVALID


def test_trainer_refuses_before_flying():
    with pytest.raises(SpaceError, match="did you mean"):
        Trainer(spec("sE3"))
    with pytest.raises(StudyError, match="--runs 1: expected an integer >= 2"):
        Trainer(spec(runs=1))
