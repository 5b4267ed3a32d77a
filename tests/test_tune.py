"""Tests of octopid.analysis.tune: parameter spaces, the objective, a small deterministic tuning run,
and the generated preset TOML."""

from __future__ import annotations

import math

import numpy as np
import pytest

from octopid.analysis import tune as T
from octopid.analysis.tune import SPACES, TRAINING, TuneResult, evaluate, scenario_cost, to_toml, tune
from octopid.kernel.sim import run_bundle
from octopid.scenario import load_scenario
from octopid.scenario.sections.controller import GainsSpec

AXES5 = ("x", "y", "z", "phi", "theta")
GROUP_AXES = {"nav": ("x", "y"), "alt": ("z",), "att": ("phi", "theta")}


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def training():
    return T._compiled_training("paper", "clip")


def run(c):
    return run_bundle(c.bundle)


def with_psi(gains, paper):
    return {**gains, "psi": paper.gains.psi.model_dump()}


def sample(space, rng):
    lo, hi = np.array(space.bounds).T
    return lo + (hi - lo) * rng.random(len(lo))


# --------------------------------------------------------------------------------------------
# spaces
# --------------------------------------------------------------------------------------------


def test_space_definitions():
    ex, cl = SPACES["expert"], SPACES["classic"]
    assert ex.expert and not cl.expert
    assert len(ex.params) == 18 and len(cl.params) == 9
    for sp in (ex, cl):
        names = [p.name for p in sp.params]
        assert len(set(names)) == len(names)
        assert all(lo < hi for lo, hi in sp.bounds)
    assert {p.name for p in cl.params} == {f"{g}.{k}" for g in GROUP_AXES for k in ("kp", "ki", "kd")}
    assert {p.name for p in ex.params} == {f"{g}.{k}" for g in GROUP_AXES
                                           for k in ("kp", "ki", "kd", "eps", "k1", "C1")}


@pytest.mark.parametrize("where", ["random", "lower", "upper"])
def test_expert_space_gains(where, paper):
    sp = SPACES["expert"]
    lo, hi = np.array(sp.bounds).T
    x = {"random": sample(sp, np.random.default_rng(11)), "lower": lo, "upper": hi}[where]
    v = {p.name: 10.0 ** xi for p, xi in zip(sp.params, x, strict=True)}
    g = sp.gains(x)
    assert set(g) == set(AXES5)  # psi stays the base scenario's classic PID
    for group, axes in GROUP_AXES.items():
        for a in axes:
            ga, pa = g[a], getattr(paper.gains, a)
            assert ga["type"] == "expert"
            for k in ("kp", "ki", "kd", "eps"):
                assert ga[k] == pytest.approx(v[f"{group}.{k}"], rel=1e-12)
            # M1, M2 as in Tables 2-3 (the paper preset)
            assert ga["M1"] == pytest.approx(pa.M1, rel=1e-12)
            assert ga["M2"] == pytest.approx(pa.M2, rel=1e-12)
            # C1..C4 and k1..k4 keep the paper's ratios; k5 = 1
            assert len(ga["C"]) == 4 and len(ga["k"]) == 5
            assert ga["C"][0] == pytest.approx(v[f"{group}.C1"], rel=1e-12)
            assert ga["k"][0] == pytest.approx(v[f"{group}.k1"], rel=1e-12)
            np.testing.assert_allclose(np.array(ga["C"]) / ga["C"][0],
                                       np.array(pa.C) / pa.C[0], rtol=1e-12)
            np.testing.assert_allclose(np.array(ga["k"][:4]) / ga["k"][0],
                                       np.array(pa.k[:4]) / pa.k[0], rtol=1e-12)
            np.testing.assert_allclose(np.array(ga["C"]) / ga["C"][0], [1, 100 / 120, 80 / 120, 60 / 120])
            np.testing.assert_allclose(np.array(ga["k"][:4]) / ga["k"][0], [1, 10 / 50, 30 / 50, 8 / 50])
            assert ga["k"][4] == 1.0
        # the axes of a group share their gains but not the dict
        if len(axes) == 2:
            assert g[axes[0]] == g[axes[1]] and g[axes[0]] is not g[axes[1]]
    spec = GainsSpec.model_validate(with_psi(g, paper))
    assert spec.psi.type == "classic"
    rows = spec.pack()
    assert rows.shape[0] == 6 and not np.isnan(rows).any()


def test_expert_space_groups(paper):
    g = SPACES["expert"].gains(sample(SPACES["expert"], np.random.default_rng(1)))
    assert (g["z"]["M1"], g["z"]["M2"]) == (10.0, 1.0)
    assert (g["x"]["M1"], g["x"]["M2"]) == (1.0, 0.4)
    assert g["phi"]["M1"] == pytest.approx(math.pi / 18)
    assert g["phi"]["M2"] == pytest.approx(math.pi / 180)


def test_classic_space_gains(paper):
    sp = SPACES["classic"]
    x = sample(sp, np.random.default_rng(5))
    v = {p.name: 10.0 ** xi for p, xi in zip(sp.params, x, strict=True)}
    g = sp.gains(x)
    assert set(g) == set(AXES5)
    for group, axes in GROUP_AXES.items():
        for a in axes:
            # the attitude loops take their derivative on the measurement (no kick)
            extra = {"derivative_on"} if group == "att" else set()
            assert set(g[a]) == {"type", "kp", "ki", "kd"} | extra
            if extra:
                assert g[a]["derivative_on"] == "measurement"
            assert g[a]["type"] == "classic"
            for k in ("kp", "ki", "kd"):
                assert g[a][k] == pytest.approx(v[f"{group}.{k}"], rel=1e-12)
    spec = GainsSpec.model_validate(with_psi(g, paper))
    assert all(getattr(spec, a).type == "classic" for a in (*AXES5, "psi"))


@pytest.mark.parametrize("where", ["random", "lower", "upper", "random2"])
def test_structured_space_keeps_the_paper_orderings(where, paper):
    """Every point of the structured space has k1 > k3 > k2 > k4 > k5, C1 > C2 > C3 > C4 >= 1
    and thresholds at fractions <= 1 of Tables 2-3 with eps < M2, also after the 4-digit
    rounding of the preset file."""
    sp = SPACES["structured"]
    assert sp.expert and sp.structured and len(sp.params) == 27
    lo, hi = np.array(sp.bounds).T
    x = {"random": sample(sp, np.random.default_rng(3)), "lower": lo, "upper": hi,
         "random2": sample(sp, np.random.default_rng(4))}[where]
    g = sp.gains(x)
    assert set(g) == set(AXES5)
    for group, axes in GROUP_AXES.items():
        for a in axes:
            ga, pa = g[a], getattr(paper.gains, a)
            for gg in (ga, {k: T._round(v) for k, v in ga.items()}):
                k1, k2, k3, k4, k5 = (float(v) for v in gg["k"])
                C1, C2, C3, C4 = (float(v) for v in gg["C"])
                assert k1 > k3 > k2 > k4 > k5 > 0
                assert C1 > C2 > C3 > C4 >= 1.0
            assert 0 < ga["M1"] <= pa.M1 * (1 + 1e-12)
            assert ga["M2"] / ga["M1"] == pytest.approx(pa.M2 / pa.M1, rel=1e-12)
            assert 0 < ga["eps"] <= pa.eps * (1 + 1e-12) and ga["eps"] < ga["M2"]
            if group == "att":
                assert ga["derivative_on"] == "measurement"
    GainsSpec.model_validate(with_psi(g, paper))


def test_structured_space_contains_tables_2_and_3(paper):
    """The paper's own rule gains (k = 50/10/30/8/7 and 5/1/3/0.8/0.7, C = 120..60 and
    12..6, thresholds as printed) are a point of the structured space."""
    sp = SPACES["structured"]
    b = {p.name: (p.lo, p.hi) for p in sp.params}
    x = []
    for p in sp.params:
        group, name = p.name.split(".")
        pa = getattr(paper.gains, GROUP_AXES[group][0])
        v = {"kp": pa.kp, "ki": pa.ki, "kd": pa.kd, "k5": pa.k[4], "kSpread": math.log10(pa.k[0] / pa.k[4]),
             "C4": pa.C[3], "CSpread": math.log10(pa.C[0] / pa.C[3]), "sM": 1.0, "sEps": 1.0}[name]
        x.append(math.log10(v))
        if name not in ("kp", "ki", "kd"):  # the paper's kp, ki, kd are outside the PID bounds
            assert b[p.name][0] <= math.log10(v) <= b[p.name][1], p.name
    g = sp.gains(np.array(x))
    for axes in GROUP_AXES.values():
        pa = getattr(paper.gains, axes[0])
        np.testing.assert_allclose(g[axes[0]]["k"], pa.k, rtol=1e-12)
        np.testing.assert_allclose(g[axes[0]]["C"], pa.C, rtol=1e-12)
        assert g[axes[0]]["M1"] == pytest.approx(pa.M1) and g[axes[0]]["eps"] == pytest.approx(pa.eps)


def test_every_space_gets_the_same_budget():
    """256 individuals per generation in every space (scipy rounds a Sobol population up to
    a power of two): 6656 evaluations for 25 generations, as the shipped presets."""
    for sp in SPACES.values():
        n = len(sp.params)
        pop = T.default_popsize(n) * n
        assert 128 < pop <= 256, sp.name
    assert T.default_popsize(18) == 8 and T.default_popsize(9) == 16  # the shipped values


def test_keeps_and_describe():
    assert set(T.KEEPS) == set(SPACES)
    assert "k1 > k3 > k2 > k4 > k5" in T.KEEPS["structured"]
    assert "drops" in T.KEEPS["expert"]
    assert T.describe("structured", 1).startswith("Gains tuned by octopid tune (space structured, seed 1)")


def test_gains_wrong_length():
    with pytest.raises(ValueError):
        SPACES["classic"].gains(np.zeros(8))


# --------------------------------------------------------------------------------------------
# objective
# --------------------------------------------------------------------------------------------


def test_scenario_cost_divergence():
    c = load_scenario("paper", ["timing.duration_s=5"]).compile()
    logs, rows, status = run(c)
    assert status != 0 and rows < c.n_steps + 1  # the paper gains diverge (3.3 s)
    cost = scenario_cost(logs, rows, status, c)
    T_ = c.n_steps * c.ts
    t_div = float(logs.t[-1])
    assert 10.0 <= cost <= 20.0
    assert cost == pytest.approx(10.0 + 10.0 * (1.0 - t_div / T_), abs=10 * 2 * c.ts / T_)


def test_scenario_cost_helix_classic_is_small():
    c = load_scenario("helix-classic").compile()
    logs, rows, status = run(c)
    assert status == 0 and rows == c.n_steps + 1
    cost = scenario_cost(logs, rows, status, c)
    # the hand-tuned classic PIDs track the 60 s helix within a few cm (0.021 when written)
    assert 0.0 < cost < 0.1
    # and the cost is the documented sum: ITAE/(T^2/2) + 0.2 saturation + 0.05 chatter
    t = logs.t
    e = np.linalg.norm(logs.ref[:, :3] - logs.state[:, :3], axis=1)
    itae = np.trapezoid(t * e, t) / (0.5 * (c.n_steps * c.ts) ** 2)
    assert itae <= cost


def test_evaluate_helix_classic_gains(training, paper):
    hc = load_scenario("helix-classic")
    total, costs = evaluate(hc.gains.model_dump(), training)
    assert len(costs) == len(TRAINING)
    assert total == pytest.approx(sum(costs))
    assert all(0.0 < c < 1.0 for c in costs)  # none diverged (a divergence costs >= 10)
    assert total < 1.0  # 0.47 when written
    # the paper's Tables 2-3 gains diverge in the training flights
    total_p, costs_p = evaluate(paper.gains.model_dump(), training)
    assert total_p >= 10.0 and max(costs_p) >= 10.0


@pytest.mark.parametrize("break_it", ["negative kp", "missing axis", "bad type", "nan"])
def test_evaluate_invalid_gains(training, paper, break_it):
    g = paper.gains.model_dump()
    if break_it == "negative kp":
        g["x"]["kp"] = -1.0
    elif break_it == "missing axis":
        del g["theta"]
    elif break_it == "bad type":
        g["z"]["type"] = "fuzzy"
    else:
        g["phi"]["kd"] = math.nan
    assert evaluate(g, training) == (1e3, [1e3] * len(training))


# --------------------------------------------------------------------------------------------
# tune
# --------------------------------------------------------------------------------------------


def small_tune(seed):
    return tune("classic", seed=seed, maxiter=1, popsize=2, workers=1)


@pytest.fixture(scope="module")
def tuned():
    return small_tune(3)


def test_tune_small_budget(tuned, training, paper):
    r = tuned
    assert isinstance(r, TuneResult)
    assert (r.space, r.base, r.seed) == ("classic", "paper", 3)
    lo, hi = np.array(SPACES["classic"].bounds).T
    assert r.x.shape == (9,) and np.all(lo <= r.x) and np.all(r.x <= hi)
    assert r.evaluations >= 18  # popsize 2 x 9 parameters, initial population + 1 generation
    assert 1 <= len(r.history) <= 2 and all(math.isfinite(h) for h in r.history)
    # each training flight once with each mixer (allocation="both", the default)
    assert list(r.costs) == [f"{label} ({mode})" for label, _ in TRAINING
                             for mode in ("clip", "prioritized")]
    assert r.cost == pytest.approx(sum(r.costs.values()))
    assert math.isfinite(r.cost) and r.cost < 1e3
    assert r.cost == pytest.approx(r.history[-1], rel=1e-12)
    # the paper's yaw gains, output limited to the hover yaw capability, conditional integration
    psi = r.gains["psi"]
    base = paper.gains.psi.model_dump()
    assert {k: psi[k] for k in ("type", "kp", "ki", "kd")} == {
        k: base[k] for k in ("type", "kp", "ki", "kd")}
    assert psi["anti_windup"] == "conditional"
    assert psi["output_limits"] == pytest.approx([-0.627, 0.627])
    assert r.gains["x"] == SPACES["classic"].gains(r.x)["x"]
    # the reported cost is the objective of the reported gains
    total, _ = evaluate(r.gains, T._compiled_training("paper", "both"))
    assert total == pytest.approx(r.cost, rel=1e-12)
    GainsSpec.model_validate(r.gains)


@pytest.mark.slow
def test_tune_is_deterministic(tuned):
    again = small_tune(3)
    np.testing.assert_array_equal(again.x, tuned.x)
    assert again.cost == tuned.cost
    assert again.costs == tuned.costs
    assert again.history == tuned.history
    other = small_tune(4)
    assert not np.array_equal(other.x, tuned.x)


def test_tune_unknown_space():
    with pytest.raises(KeyError):
        tune("nonsense", maxiter=1, popsize=2, workers=1)


# --------------------------------------------------------------------------------------------
# to_toml
# --------------------------------------------------------------------------------------------


def assert_gains_close(loaded, gains, rtol=5e-4):
    for a in ("x", "y", "z", "phi", "theta", "psi"):
        got = getattr(loaded.gains, a).model_dump()
        want = GainsSpec.model_validate(gains).model_dump()[a]
        assert got.keys() == want.keys(), a
        for k, w in want.items():
            if isinstance(w, float) and math.isfinite(w):
                assert got[k] == pytest.approx(w, rel=rtol), (a, k)
            elif isinstance(w, list) and all(isinstance(u, float) and math.isfinite(u) for u in w):
                np.testing.assert_allclose(got[k], w, rtol=rtol, err_msg=f"{a}.{k}")
            else:
                assert got[k] == w, (a, k)


def test_to_toml_loads_and_reproduces_gains(tmp_path, tuned):
    text = to_toml(tuned, "paper-tuned-classic", "tuned in a test", "octopid tune --space classic")
    assert text.startswith("# generated by: octopid tune --space classic")
    p = tmp_path / "paper-tuned-classic.toml"
    p.write_text(text)
    sc = load_scenario(p)
    assert sc.name == "paper-tuned-classic"
    assert sc.description == "tuned in a test"
    assert_gains_close(sc, tuned.gains)
    # everything else comes from the base (extends = "paper")
    base = load_scenario("paper")
    for section in ("airframe", "limits", "trajectory", "timing", "initial", "allocation", "safety"):
        assert getattr(sc, section).model_dump() == getattr(base, section).model_dump(), section
    assert all(getattr(sc.gains, a).type == "classic" for a in AXES5)


def test_to_toml_expert_gains(tmp_path, paper):
    sp = SPACES["expert"]
    x = sample(sp, np.random.default_rng(2))
    gains = with_psi(sp.gains(x), paper)
    res = TuneResult(space="expert", base="paper", seed=9, x=x, cost=1.25,
                     costs={label: 0.3125 for label, _ in TRAINING}, gains=gains,
                     evaluations=10, wall_s=1.0)
    p = tmp_path / "e.toml"
    p.write_text(to_toml(res, "e", "expert gains", "octopid tune --seed 9"))
    sc = load_scenario(p)
    assert all(getattr(sc.gains, a).type == "expert" for a in AXES5)
    assert_gains_close(sc, gains)


def test_to_toml_escapes_strings(tmp_path, tuned):
    p = tmp_path / "q.toml"
    p.write_text(to_toml(tuned, 'my "best"', "C:\\tune\\run 1", "octopid tune"))
    sc = load_scenario(p)
    assert sc.name == 'my "best"' and sc.description == "C:\\tune\\run 1"
