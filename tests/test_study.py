"""Studies: sampling, validation, Dask execution (workers, chunks, a killed worker, resume),
statistics and the command line.  The Dask tests fly a few hundred short flights."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import octopid
from conftest import default_sigint
from octopid.kernel import inflight
from octopid.kernel.sim import log_buffers, new_work, run_steps
from octopid.kernel.spec import spec_of
from octopid.study import engine, sampling
from octopid.study import stats as sst
from octopid.study.cluster import dask_client
from octopid.study.compare import compare
from octopid.study.montecarlo import montecarlo
from octopid.study.options import StudyOptions, study_options
from octopid.study.page import expected_figures
from octopid.study.traces import trace_study
from test_review import (  # the page helpers and the headless Chromium fixture
    assert_clean_load,
    browser,  # noqa: F401
    decoded,
    figure_specs,
    open_page,
    rendered_plots,
)

SRC = str(Path(octopid.__file__).resolve().parents[1])

# --------------------------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------------------------


def test_study_options_are_one_object_built_from_keywords():
    """``montecarlo(scenario, runs, vary, **fields)`` and ``compare`` build one StudyOptions;
    a given one is taken with the keywords replacing its fields; an unknown field fails."""
    o = study_options(None, 5, ["airframe.mass_kg=uniform(8, 9)"], {"seed": 3, "out": "x"})
    assert o == StudyOptions(runs=5, vary=("airframe.mass_kg=uniform(8, 9)",), seed=3,
                             out=Path("x"))
    assert o.vary == (sampling.parse_vary("airframe.mass_kg=uniform(8, 9)"),)
    assert o.spec({"run": "hover"}).seed == 3 and o.spec({"run": "hover"}).runs == 5
    assert study_options(o, 7, (), {"html": True}) == dataclasses.replace(o, runs=7, html=True)
    assert study_options(o, None, (), {}) is not None and o.figures and not o.resume
    with pytest.raises(TypeError, match="runs"):
        study_options(None, None, (), {})
    with pytest.raises(TypeError):
        study_options(None, 5, (), {"bogus": 1})
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.runs = 6  # type: ignore[misc]


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------

CONTINUOUS = ["normal(1.5, 0.3)", "uniform(-2, 5)", "loguniform(0.01, 10)"]


@pytest.mark.parametrize("sampler", sampling.SAMPLERS)
@pytest.mark.parametrize("text", CONTINUOUS)
def test_continuous_dists_have_the_named_distribution(text, sampler):
    d = sampling.parse_dist("k", text)
    (x,) = sampling.sample([d], 2000, sampler, master_seed=7)
    p = stats.kstest(x, d.frozen().cdf).pvalue
    assert p > 0.01, (text, sampler, p)
    # and not some other distribution (the test has power)
    other = stats.norm(np.mean(x) + 0.3 * np.std(x), np.std(x))
    assert stats.kstest(x, other.cdf).pvalue < 1e-3


@pytest.mark.parametrize("sampler", sampling.SAMPLERS)
@pytest.mark.parametrize("text, values", [("int(-2, 4)", list(range(-2, 5))),
                                          ("choice(0.5, 2, 7.25)", [0.5, 2.0, 7.25]),
                                          ("choice(1, 2, 3, 5)", [1, 2, 3, 5])])
def test_discrete_dists_are_uniform_over_their_values(text, values, sampler):
    d = sampling.parse_dist("k", text)
    (x,) = sampling.sample([d], 1400, sampler, master_seed=3)
    assert set(np.unique(x).tolist()) == set(values)
    counts = np.array([(x == v).sum() for v in values])
    assert stats.chisquare(counts).pvalue > 0.01
    assert d.integer == all(isinstance(v, int) for v in values)
    assert x.dtype == (np.int64 if d.integer else np.float64)


def test_lhs_and_sobol_are_what_they_name():
    n = 256
    u = sampling.unit_points(n, 3, "lhs", 11)
    for j in range(3):  # one point in each of the n strata of every coordinate
        assert sorted(np.floor(u[:, j] * n).astype(int)) == list(range(n))
    s = sampling.unit_points(n, 3, "sobol", 11)
    for j in range(3):  # a (0, m, 1)-net: one point in each elementary interval
        assert sorted(np.floor(s[:, j] * n).astype(int)) == list(range(n))
    r = sampling.unit_points(n, 3, "random", 11)
    assert len(set(np.floor(r[:, 0] * n).astype(int))) < n  # i.i.d. points are not
    assert np.array_equal(sampling.unit_points(n, 3, "sobol", 11), s)  # deterministic
    assert not np.array_equal(sampling.unit_points(n, 3, "sobol", 12), s)


def test_flight_seeds_depend_on_master_and_index_only():
    all_ = sampling.flight_seeds(5, 100)
    assert np.array_equal(sampling.flight_seeds(5, 30, start=70), all_[70:])
    assert len(set(all_.tolist())) == 100 and (all_ >= 0).all()
    want = np.random.SeedSequence(5, spawn_key=(42,)).generate_state(1, np.uint64)[0] >> 1
    assert all_[42] == int(want)
    assert not np.array_equal(sampling.flight_seeds(6, 100), all_)


@pytest.mark.parametrize("item, fragment", [
    ("gains.x.kp=unif(0, 1)", "gains.x.kp = unif(0, 1): unknown distribution"),
    ("gains.x.kp=normal(1)", "gains.x.kp = normal(1): expected two arguments"),
    ("gains.x.kp=normal(1, 0)", "gains.x.kp = normal(1, 0): expected a standard deviation"),
    ("gains.x.kp=uniform(2, 1)", "gains.x.kp = uniform(2, 1): expected a < b"),
    ("gains.x.kp=loguniform(0, 1)", "gains.x.kp = loguniform(0, 1): expected 0 < a < b"),
    ("gains.x.kp=int(1.5, 3)", "gains.x.kp = int(1.5, 3): expected integer bounds"),
    ("gains.x.kp=choice()", "gains.x.kp = choice(): expected at least one value"),
    ("gains.x.kp=uniform(a, 1)", "gains.x.kp = uniform(a, 1): expected numbers"),
    ("gains.x.kp=3", "gains.x.kp = 3: expected a distribution"),
    ("gains.x.kp", "gains.x.kp = (nothing): expected KEY=DIST"),
])
def test_bad_dists_are_one_line_errors(item, fragment):
    with pytest.raises(sampling.DistError) as exc:
        sampling.parse_vary(item)
    assert str(exc.value).startswith(fragment)
    assert "\n" not in str(exc.value)


def test_pi_arguments():
    d = sampling.parse_dist("k", "uniform(-pi/20, pi/20)")
    assert d.args == (-np.pi / 20, np.pi / 20)


# --------------------------------------------------------------------------------------------
# Plans: validation before any flight
# --------------------------------------------------------------------------------------------


def _spec(vary, scenario="paper-tuned", **kw):
    return engine.StudySpec(arms={"run": scenario}, runs=kw.pop("runs", 50),
                            vary=tuple(sampling.parse_vary(v) for v in vary),
                            overrides=kw.pop("overrides", ("timing.duration_s=2",)), **kw)


@pytest.mark.parametrize("vary, fragment", [
    ("gains.x.kpp=uniform(0, 1)", "gains.x.kpp = uniform(0, 1): unknown key"),
    ("allocation.mode=uniform(0, 1)", "allocation.mode = uniform(0, 1): allocation.mode is not "
                                      "a numeric key"),
    ("limits.thrust_N=uniform(1, 2)", "limits.thrust_N = uniform(1, 2): limits.thrust_N is a list"),
    ("gains.x.C.7=uniform(0, 1)", "gains.x.C.7 = uniform(0, 1): gains.x.C is a list of 4"),
    ("gains.x.kp=normal(0.5, 1)", "gains.x.kp = normal(0.5, 1): the sampled value -"),
    ("timing.substeps=uniform(1, 3)", "timing.substeps = uniform(1, 3): the sampled value"),
    ("airframe.speed_min_rpm=uniform(100, 4000)", "airframe.speed_min_rpm = uniform(100, 4000):"
                                                  " the sampled value"),
])
def test_bad_keys_and_values_fail_before_any_flight(vary, fragment):
    with pytest.raises(engine.StudyError) as exc:
        engine.make_plan(_spec([vary]))
    assert str(exc.value).startswith(fragment), str(exc.value)


def test_a_value_that_changes_the_bundle_shapes_is_refused():
    with pytest.raises(engine.StudyError) as exc:  # still air in some flights, wind in others
        engine.make_plan(_spec(["wind.mean_m_s.0=choice(0, 2)"]))
    assert str(exc.value).startswith("wind.mean_m_s.0 = choice(0, 2): the value ")
    assert "changes the shape of the compiled scenario from flight 0's (wind:" in str(exc.value)
    plan = engine.make_plan(_spec(["wind.mean_m_s.0=uniform(1, 3)", "faults.0.t_s=uniform(0.5, 2)",
                                   "wind.seed=int(0, 1000)"], scenario="octo-x-rotor-out"))
    assert plan.seed_key and "seed" in plan.overrides(0)  # every flight its own seed


def test_plan_samples_every_key_and_list_entries():
    plan = engine.make_plan(_spec(["gains.x.C.0=uniform(0.3, 0.4)", "timing.substeps=int(1, 3)",
                                   "model.mass_kg=normal(8, 0.1)"], sampler="lhs"))
    assert plan.keys == ["gains.x.C.0", "timing.substeps", "model.mass_kg"]
    ov = plan.overrides(3)
    assert isinstance(ov["timing.substeps"], int) and isinstance(ov["gains.x.C.0"], float)
    sc = octopid.load_scenario("paper-tuned", {"timing.duration_s": 2, **ov})
    assert sc.gains.x.C[0] == ov["gains.x.C.0"] and sc.model.mass_kg == ov["model.mass_kg"]


# --------------------------------------------------------------------------------------------
# Dask: workers, chunks, a killed worker, resume
# --------------------------------------------------------------------------------------------

STUDY = dict(runs=160, vary=("airframe.mass_kg=uniform(7.5, 10.5)", "gains.z.kp=loguniform(2, 20)",
                             "initial.position_m.0=normal(0, 0.3)"),
             overrides=("timing.duration_s=4",), seed=11, sampler="random", figures=False)


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def reference(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    r = montecarlo("paper-tuned", client=client, out=out, **STUDY)
    return r


def test_reference_study_has_every_flight_once(reference):
    df = reference.table
    assert list(df["flight"]) == list(range(STUDY["runs"]))
    # the heavy end fails (diverges, or crashes on paper.toml's ground): both are covered
    assert "ok" in set(df["status"]) and set(df["status"]) & {"diverged", "crashed"}
    assert reference.plan.n_chunks > 4
    for col in ("seed", "airframe.mass_kg", "gains.z.kp", "initial.position_m.0", "t_end_s",
                *inflight.METRIC_NAMES):
        assert col in df.columns


def test_study_flights_equal_single_runs(reference):
    """A row of the table is exactly the flight a single run of its scenario flies."""
    plan = reference.plan
    df = reference.table
    for i in (0, int(df["status"].ne("ok").to_numpy().argmax()), STUDY["runs"] - 1):
        sc = octopid.load_scenario("paper-tuned", [*STUDY["overrides"]] + [
            f"{k}={v!r}" for k, v in plan.overrides(i).items()])
        c = sc.compile()
        wk = new_work(c.bundle)
        acc = inflight.new_accumulator(plan.warmup_s, c.meta["hover_speed_rad_s"])
        status = run_steps(spec_of(c.bundle), c.bundle, wk, log_buffers(0, 8), acc, c.bundle.n_steps + 1)
        assert df["status_code"][i] == status
        assert df["steps"][i] == wk.iv[0]
        for name, v in inflight.summarize(acc).items():
            assert df[name][i] == v or (np.isnan(v) and np.isnan(df[name][i]))


@pytest.mark.slow
def test_table_is_the_same_for_1_worker_2_workers_and_other_chunks(reference, client, tmp_path):
    other_chunk = montecarlo("paper-tuned", client=client, out=tmp_path / "c7", chunk=7, **STUDY)
    assert other_chunk.plan.chunk != reference.plan.chunk
    pd.testing.assert_frame_equal(other_chunk.table, reference.table, check_exact=True)
    one = montecarlo("paper-tuned", workers=1, out=tmp_path / "w1", chunk=23, **STUDY)
    pd.testing.assert_frame_equal(one.table, reference.table, check_exact=True)
    on_disk = pd.read_parquet(tmp_path / "w1" / "flights.parquet")
    pd.testing.assert_frame_equal(on_disk, reference.table, check_exact=True)


def test_resume_after_an_interrupt_gives_the_same_table(reference, client, tmp_path):
    calls = []

    def interrupt_after_three_chunks(done, total, elapsed):
        calls.append(done)
        if len(calls) == 4:  # the first call is the start
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        montecarlo("paper-tuned", client=client, out=tmp_path, chunk=10,
                   progress=interrupt_after_three_chunks, **STUDY)
    written = sorted((tmp_path / "chunks").glob("*.parquet"))
    assert 3 <= len(written) < 16 and not (tmp_path / "flights.parquet").exists()
    resumed = []
    r = montecarlo("paper-tuned", client=client, out=tmp_path, resume=True,
                   progress=lambda d, t, e: resumed.append(d), **STUDY)
    assert resumed[0] == 10 * len(written)  # the written chunks were not flown again
    pd.testing.assert_frame_equal(r.table, reference.table, check_exact=True)
    with pytest.raises(engine.StudyError, match="--resume: .* holds a different study"):
        montecarlo("paper-tuned", client=client, out=tmp_path, resume=True,
                   **{**STUDY, "seed": 12})


@pytest.fixture(scope="module")
def rule5(client, tmp_path_factory):
    """The reference study compared with the same preset, x axis forced to rule 5 in b."""
    return compare("paper-tuned", "paper-tuned", overrides_b=("gains.x.force_rule=rule5",),
                   client=client, out=tmp_path_factory.mktemp("rule5"), **STUDY)


def test_compare_flies_common_random_numbers(reference, rule5, client, tmp_path):
    # the same scenario twice is refused before any flight (issue 19)
    with pytest.raises(engine.StudyError, match="resolve to the same scenario"):
        compare("paper-tuned", "paper-tuned", client=client, out=tmp_path / "same", **STUDY)
    assert not (tmp_path / "same").exists()
    # arm a of a comparison is the Monte Carlo of a, flight by flight
    cmp = rule5
    t = cmp.table
    for col in ("status", *inflight.METRIC_NAMES):
        assert np.array_equal(t[f"a_{col}"].to_numpy(), reference.table[col].to_numpy(),
                              equal_nan=col != "status"), col
    both = (t["a_status"] == "ok") & (t["b_status"] == "ok")
    assert (t["d_rms_3d_m"][both] != 0).mean() > 0.5  # b is another controller
    d = (t["b_rms_3d_m"] - t["a_rms_3d_m"])[both]
    assert np.array_equal(t["d_rms_3d_m"][both], d)
    w = stats.wilcoxon(t["a_rms_3d_m"][both], t["b_rms_3d_m"][both])
    assert cmp.summary["metrics"]["rms_3d_m"]["wilcoxon_p"] == pytest.approx(w.pvalue)


@pytest.mark.slow
def test_a_killed_worker_loses_no_flight(reference, client, tmp_path):
    """SIGKILL a worker process while it flies a chunk: Dask reruns its chunks elsewhere."""
    killed = {}

    def kill_a_busy_worker(done, total, elapsed):
        if killed or done == 0:
            return
        busy = {w: ts for w, ts in client.processing().items() if ts}
        pids = client.run(os.getpid)
        addr = next(iter(busy), next(iter(pids)))
        os.kill(pids[addr], signal.SIGKILL)
        killed.update(addr=addr, pid=pids[addr], done=done, busy=bool(busy))

    r = montecarlo("paper-tuned", client=client, out=tmp_path, chunk=4,
                   progress=kill_a_busy_worker, **STUDY)
    assert killed and killed["done"] < STUDY["runs"] and killed["busy"]
    pd.testing.assert_frame_equal(r.table, reference.table, check_exact=True)
    assert killed["pid"] not in client.run(os.getpid).values()


# --------------------------------------------------------------------------------------------
# Traces (--traces) and the study page (--html)
# --------------------------------------------------------------------------------------------


def _first_failed(df) -> int:
    return int(df["status"].ne("ok").to_numpy().argmax())


def test_traces_are_the_flights_the_batch_flew(reference):
    """A full-rate trace recomputes the batch's in-kernel metrics of that flight."""
    df = reference.table
    flights = (0, _first_failed(df), STUDY["runs"] - 1)
    assert df["status"][flights[1]] != "ok"
    traced = trace_study(reference.plan, {"run": df}, flights, every=1)
    assert [tr.flight for tr in traced] == sorted(flights)
    warm = reference.plan.warmup_s
    for tr in traced:
        row = df.iloc[tr.flight]
        fr = tr.frame
        assert tr.status == row["status"] and len(fr) == row["steps"]
        assert fr["t_s"].iloc[-1] == row["t_end_s"]
        after = fr["t_s"].to_numpy() >= warm
        d = fr[["x_m", "y_m", "z_m"]].to_numpy() - fr[["x_d_m", "y_d_m", "z_d_m"]].to_numpy()
        e2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
        if after.any():
            assert np.sqrt(e2[after]).max() == row["max_3d_m"]
            assert np.sqrt(e2[after].mean()) == pytest.approx(row["rms_3d_m"], rel=1e-12)
        else:  # diverged before the warm-up ended
            assert np.isnan(row["rms_3d_m"])
        assert fr["f_T_N"].max() == row["thrust_max_N"]


@pytest.fixture(scope="module")
def pages(reference, rule5, tmp_path_factory):
    """study.html and traces.parquet of the reference Monte Carlo and of the comparison,
    written from their tables (no flight flown again but the traced ones)."""
    from octopid.study import compare as cp
    from octopid.study import montecarlo as mc

    out = tmp_path_factory.mktemp("pages")
    df = reference.table
    flights = (3, _first_failed(df))
    mc.write_outputs(reference.plan, df, out / "mc", figures=False, html=True, traces=flights)
    where = Path(rule5.files[0]).parent
    a = engine.read_arm(rule5.plan, where, "a")
    b = engine.read_arm(rule5.plan, where, "b")
    cp.write_outputs(rule5.plan, a, b, out / "cp", figures=False, html=True, traces=(7,))
    return {"mc": out / "mc", "cp": out / "cp", "flights": flights, "a": a, "b": b}


def _specs(path: Path) -> list[dict]:
    return list(figure_specs(path.read_text()).values())


def _series(spec: dict, name: str) -> dict:
    (tr,) = [t for t in spec["data"] if t.get("name") == name]
    return tr


def _title(spec: dict) -> str:
    return spec["layout"]["title"]["text"]


def test_montecarlo_page_content(reference, pages):
    from octopid.study import figures as fg

    df, plan = reference.table, reference.plan
    page = pages["mc"] / "study.html"
    text = page.read_text()
    specs = _specs(page)
    # 2 distribution charts, 2 per varied key, 3 failure maps (3 keys), 2 per traced flight
    assert len(specs) == 2 + 2 * 3 + 3 + 2 * 2 == expected_figures(plan, 2)
    assert text.count('class="octopid-figure"') == len(specs)
    f = reference.summary["failure"]
    assert f"{100 * f['p']:.2f} % [{100 * f['ci'][0]:.2f}, {100 * f['ci'][1]:.2f}] % " \
           f"({f['k']} of {f['n']})" in text
    med = reference.summary["metrics"]["rms_3d_m"]["median"]
    assert f"{med['value']:.4g} [{med['ci'][0]:.4g}, {med['ci'][1]:.4g}]" in text
    assert "octopid montecarlo paper-tuned --runs 160 --set timing.duration_s=4" in text
    by = {_title(sp): sp for sp in specs}
    hist = by["Distribution of the RMS 3-D error after the warm-up (m)"]["data"][0]
    n_ok = int((df["status"] == "ok").sum())
    assert decoded(hist["y"])[:-1].sum() == n_ok and hist["name"].startswith(f"paper-tuned ({n_ok}")
    ecdf = by["Empirical CDF (dotted: 5 / 95 %, dashed: median)"]["data"][0]
    assert decoded(ecdf["y"])[-1] == 1.0 and len(decoded(ecdf["x"])) == n_ok
    bd = fg.binned(df, "airframe.mass_kg", "rms_3d_m", False)
    rate = _series(by["Mission failure rate against airframe.mass_kg"],
                   "paper-tuned (Wilson 95 %)")
    np.testing.assert_allclose(decoded(rate["y"]), bd.rate.astype(np.float32))
    # the rate of flights that failed their mission (the [criteria] verdict, not only divergence)
    assert np.nansum(bd.rate * bd.flights) == pytest.approx(np.sum(fg.failed(df)))
    assert bd.flights.sum() == len(df) and np.nanmax(bd.rate) > 0
    g = fg.failure_grid(df, "airframe.mass_kg", "gains.z.kp")
    hm = by["Mission failure rate over airframe.mass_kg and gains.z.kp"]["data"][0]
    np.testing.assert_array_equal(decoded(hm["z"]).reshape(g.rate.T.shape), g.rate.T)
    for flight in pages["flights"]:
        pos = [sp for t, sp in by.items() if t.startswith(f"Flight {flight} (")]
        assert len(pos) == 1 and {"x", "y", "z", "x_d (reference)"} <= {
            tr["name"] for tr in pos[0]["data"]}


def test_traces_parquet_is_the_decimated_trace(reference, pages):
    from octopid.study.traces import read_traces

    tr, info = read_traces(pages["mc"] / "traces.parquet")
    assert list(tr.columns[:3]) == ["flight", "arm", "t_s"] and set(tr["arm"]) == {"run"}
    assert info["every"] == 10 and info["ts_s"] == 1e-3  # one row per 10 ms
    full = {t.flight: t.frame for t in trace_study(reference.plan, {"run": reference.table},
                                                   pages["flights"], every=1)}
    for flight in pages["flights"]:
        got = tr[tr["flight"] == flight].drop(columns=["flight", "arm"]).reset_index(drop=True)
        n = len(full[flight])
        keep = sorted(set(range(0, n, 10)) | {n - 1})
        want = full[flight].iloc[keep].reset_index(drop=True)
        pd.testing.assert_frame_equal(got, want, check_exact=True)
    assert [f["status"] for f in info["flights"]] == [
        reference.table["status"][i] for i in sorted(pages["flights"])]


def test_compare_page_content(rule5, pages):
    page = pages["cp"] / "study.html"
    text = page.read_text()
    specs = _specs(page)
    # paired 2, distributions 2, 2 per key, 3 failure maps per arm, 2 for the traced flight
    assert len(specs) == 2 + 2 + 2 * 3 + 2 * 3 + 2 == expected_figures(rule5.plan, 1, compare=True)
    s = rule5.summary
    p = s["metrics"]["rms_3d_m"]["wilcoxon_p"]
    assert f"<td class=\"\">{p:.3g}</td>" in text
    w = s["win"]
    assert f"{100 * w['a_wins']:.1f} %" in text and f"{100 * w['b_wins']:.1f} %" in text
    by = {_title(sp): sp for sp in specs}
    sc = _series(by["RMS 3-D error after the warm-up (m), flight by flight"],
                 "a flight completed by both")
    both = (pages["a"]["status"] == "ok") & (pages["b"]["status"] == "ok")
    np.testing.assert_array_equal(decoded(sc["x"]),
                                  pages["a"]["rms_3d_m"][both].to_numpy(dtype=np.float32))
    np.testing.assert_array_equal(decoded(sc["y"]),
                                  pages["b"]["rms_3d_m"][both].to_numpy(dtype=np.float32))
    hist = by["Paired differences b - a of the RMS 3-D error after the warm-up (m)"]["data"][0]
    assert decoded(hist["y"])[:-1].sum() <= both.sum()
    assert {"paper-tuned: x", "paper-tuned [b: gains.x.force_rule=rule5]: x"} <= {
        tr["name"] for tr in by[next(t for t in by if t.startswith("Flight 7 ("))]["data"]}


@pytest.mark.browser
def test_study_pages_render_in_chromium(browser, pages):  # noqa: F811
    """Both pages load offline in headless Chromium without a JS error, every plot drawn."""
    for kind in ("mc", "cp"):
        path = pages[kind] / "study.html"
        n = len(_specs(path))
        info = open_page(browser, path)
        assert_clean_load(info, n)
        plots = rendered_plots(browser)
        assert len(plots) == n
        assert all(p["svg"] >= 1 and p["traces"] >= 1 for p in plots), plots
        assert all(p["paths"] >= 1 or p["heatmaps"] >= 1 for p in plots), plots
        print(f"\n{kind} study.html ({path.stat().st_size / 1e6:.2f} MB, {n} plots) rendered "
              f"in {info['ready']['ms']:.0f} ms")


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def test_wilson_interval_and_bootstrap():
    w = sst.wilson(3, 100)
    z = stats.norm.ppf(0.975)
    p, n = 0.03, 100
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert w["ci"] == pytest.approx([centre - half, centre + half], rel=1e-9)
    x = np.random.default_rng(0).normal(2.0, 1.0, 4000)
    d = sst.describe(x, seed=1)
    assert d["mean"]["ci"][0] < 2.0 < d["mean"]["ci"][1]
    assert d["mean"]["ci"][1] - d["mean"]["ci"][0] == pytest.approx(2 * 1.96 / np.sqrt(4000),
                                                                    rel=0.2)
    assert d["q05"]["value"] == pytest.approx(stats.norm.ppf(0.05, 2.0), abs=0.1)
    assert sst.describe(x, seed=1) == d  # reproducible


def test_win_rate_counts_failures():
    w = sst.win_rate([1.0, 2.0, np.nan, 1.0, np.nan], [False, False, True, False, True],
                     [2.0, 1.0, 0.5, np.nan, np.nan], [False, False, False, True, True])
    assert (w["a_wins"], w["b_wins"], w["ties"]) == (0.4, 0.4, 0.2)


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=SRC)
    return subprocess.run([sys.executable, "-m", "octopid.cli", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=120)


@pytest.mark.parametrize("vary, start", [
    ("gains.x.nope=uniform(0, 1)", "octopid: error: gains.x.nope = uniform(0, 1): unknown key"),
    ("gains.x.kp=gauss(0, 1)", "octopid: error: gains.x.kp = gauss(0, 1): unknown distribution"),
    ("trajectory.kind=choice(1, 2)", "octopid: error: trajectory.kind = choice(1, 2): "
                                     "trajectory.kind is not a numeric key"),
    ("airframe.mass_kg=normal(1, 3)", "octopid: error: airframe.mass_kg = normal(1, 3): the "
                                      "sampled value -"),
])
def test_cli_bad_vary_is_one_line_and_exit_2(vary, start, tmp_path):
    t0 = time.perf_counter()
    p = _cli("montecarlo", "paper-tuned", "--runs", "20", "--vary", vary, "--out",
             str(tmp_path / "o"), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(start), p.stderr
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written
    assert time.perf_counter() - t0 < 60


@pytest.mark.parametrize("command, traces, start", [
    ("montecarlo", "-1", "octopid: error: argument --traces: got '-1'; expected comma-separated "
                         "flight indices >= 0, e.g. 0,5,17"),
    ("montecarlo", "x", "octopid: error: argument --traces: got 'x'; expected comma-separated"),
    ("montecarlo", "0,,3", "octopid: error: argument --traces: got '0,,3'; expected"),
    ("montecarlo", "2.5", "octopid: error: argument --traces: got '2.5'; expected"),
    ("montecarlo", ",".join(map(str, range(21))), "octopid: error: argument --traces: got 21 "
                                                   "flights; expected at most 20"),
    ("montecarlo", "6", "octopid: error: --traces 6: flight 6 is not in the study; expected "
                        "flight indices 0..5 (--runs 6)"),
    ("compare", "2,9", "octopid: error: --traces 2,9: flight 9 is not in the study; expected "
                       "flight indices 0..5 (--runs 6)"),
])
def test_cli_bad_traces_is_one_line_and_exit_2(command, traces, start, tmp_path):
    scenarios = ["paper-tuned"] if command == "montecarlo" else ["paper-tuned", "paper-tuned"]
    p = _cli(command, *scenarios, "--runs", "6", "--traces", traces, "--html", "--out",
             str(tmp_path / "o"), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(start), p.stderr
    assert "Traceback" not in p.stderr + p.stdout
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


@pytest.mark.slow
def test_cli_html_and_traces(tmp_path):
    """--html writes study.html; --traces writes traces.parquet, each traced flight the
    single run (octopid.simulate) of its scenario, one row per 10 ms and the last step."""
    from octopid.study.traces import read_traces

    common = ["--runs", "6", "--set", "timing.duration_s=3", "--vary",
              "airframe.mass_kg=uniform(7.6, 11)", "--seed", "2", "--workers", "1", "--no-plots",
              "--html"]
    p = _cli("montecarlo", "paper-tuned", *common, "--traces", "5,0", "--out", str(tmp_path / "mc"),
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    q = _cli("compare", "paper-tuned", "paper-tuned-classic", *common, "--traces", "4",
             "--out", str(tmp_path / "cp"), cwd=tmp_path)
    assert q.returncode == 0, q.stderr
    plan = engine.make_plan(engine.StudySpec(
        arms={"a": "paper-tuned", "b": "paper-tuned-classic"}, runs=6,
        vary=(sampling.parse_vary("airframe.mass_kg=uniform(7.6, 11)"),),
        overrides=("timing.duration_s=3",), seed=2))
    for folder, arms, flights in (("mc", {"run": "paper-tuned"}, (0, 5)),
                                  ("cp", {"a": "paper-tuned", "b": "paper-tuned-classic"}, (4,))):
        out = tmp_path / folder
        n_specs = len(_specs(out / "study.html"))
        assert n_specs == expected_figures(plan, len(flights), compare=folder == "cp")
        table = pd.read_parquet(out / "flights.parquet")
        tr, info = read_traces(out / "traces.parquet")
        assert sorted(set(zip(tr["flight"], tr["arm"], strict=True))) == sorted(
            (f, a) for f in flights for a in arms)
        for arm, source in arms.items():
            for i in flights:
                sc = octopid.load_scenario(source, ["timing.duration_s=3"] + [
                    f"{k}={v!r}" for k, v in plan.overrides(i).items()])
                want = octopid.simulate(sc).to_frame()
                keep = sorted(set(range(0, len(want), 10)) | {len(want) - 1})
                got = tr[(tr["flight"] == i) & (tr["arm"] == arm)]
                pd.testing.assert_frame_equal(
                    got.drop(columns=["flight", "arm"]).reset_index(drop=True),
                    want.iloc[keep].reset_index(drop=True), check_exact=True)
                status = table["status" if arm == "run" else f"{arm}_status"][i]
                t_end = table["t_end_s" if arm == "run" else f"{arm}_t_end_s"][i]
                assert got["t_s"].iloc[-1] == t_end
                assert {"flight": i, "arm": arm, "status": status, "rows": len(got)} in info["flights"]


@pytest.mark.slow
def test_cli_ctrl_c_then_resume_gives_the_uninterrupted_table(client, tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) mid-study: exit 130,
    the chunks so far stay on disk, no worker is left; --resume completes the same table.

    The workers fly faster than the client writes chunks, so chunks of short flights all
    land within a few tens of ms of the third one and a SIGINT under load could find the
    study done.  Chunks of 3 flights of 60 s (180 000 steps, about 0.1 s each) leave 1.4-1.9 s
    of flying after the third chunk is written (measured, load 3; longer under load), and
    6-9 of the 32 chunks were on disk at the interrupt."""
    out = tmp_path / "mc"
    args = ["montecarlo", "paper-tuned", "--runs", "96", "--set", "timing.duration_s=60",
            "--vary", "airframe.mass_kg=uniform(7.6, 9.4)", "--seed", "3", "--chunk", "3",
            "--workers", "2", "--no-plots", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=SRC)
    p = subprocess.Popen([sys.executable, "-m", "octopid.cli", *args], env=env, cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, preexec_fn=default_sigint)
    t0 = time.perf_counter()
    # the study writes into a hidden sibling of its folder until it is complete
    while len(list(tmp_path.glob(".mc.octopid-*/chunks/*.parquet"))) < 3 and \
            time.perf_counter() - t0 < 90:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == "octopid: interrupted"
    assert "Traceback" not in stderr  # the workers ignore SIGINT; the client stops them
    assert "--resume continues the study" in " ".join(stdout.split())
    written = len(list(out.glob("chunks/*.parquet")))
    assert 3 <= written < 32 and not (out / "flights.parquet").exists()
    r = _cli(*args, "--resume", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    want = montecarlo("paper-tuned", 96, ["airframe.mass_kg=uniform(7.6, 9.4)"],
                      overrides=["timing.duration_s=60"], seed=3, client=client,
                      out=tmp_path / "ref", figures=False)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "flights.parquet"), want.table,
                                  check_exact=True)
