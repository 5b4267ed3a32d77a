"""The batch kernel flies every flight exactly as a single run does (bit for bit)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import octopid
from octopid.kernel import batch, inflight
from octopid.kernel.loop import run_steps
from octopid.kernel.spec import spec_of
from octopid.kernel.work import IV_STEP, log_buffers, new_work

# flights of one structure that differ in many numbers; one diverges (too heavy)
FLIGHTS = [
    ("paper-tuned", {"airframe.mass_kg": 8.0}),
    ("paper-tuned", {"airframe.mass_kg": 8.6, "gains.z.kp": 4.0}),
    ("paper-tuned", {"airframe.mass_kg": 9.5, "safety.max_tilt_deg": 2.0}),  # diverges
    ("paper-tuned", {"allocation.mode": "prioritized", "gains.x.C.0": 0.5}),
    ("paper-tuned", {"airframe.motor_time_constant_s": 0.03, "timing.substeps": 2}),
    ("paper-tuned", {"model.mass_kg": 8.8, "trajectory.radius": 2.0}),
    ("paper-tuned", {"initial.position_m": [0.5, 2.5, 0.0], "gains.phi.kd": 3.0}),
]
DURATION = {"timing.duration_s": 4.0}
WARMUP_S = 1.0

# the real world: wind, turbulence, drag, sensors, a rotor fault, the ground; per-flight seeds
WORLD = {"wind.mean_m_s": [2.0, 0.0, 0.0], "wind.turbulence": "moderate",
         "sensors.profile": "rtk", "sensors.latency_steps": 3, "ground.enabled": True,
         "faults.0.t_s": 2.0}
WORLD_FLIGHTS = [
    ("octo-x-rotor-out", {**WORLD, "seed": 1}),
    ("octo-x-rotor-out", {**WORLD, "seed": 2}),
    # a hard touchdown by construction: 6 m/s down from 1 m, in the same world
    ("octo-x-rotor-out", {**WORLD, "seed": 5, "initial.position_m": [0.0, 3.0, 1.0],
                          "initial.velocity_m_s": [0.0, 0.0, -6.0]}),
    ("octo-x-rotor-out", {**WORLD, "seed": 2, "wind.mean_m_s.1": -3.0, "faults.0.t_s": 1.0}),
    ("octo-x-rotor-out", {**WORLD, "seed": 3, "faults.0.detection_delay_s": "never",
                          "airframe.speed_max_rpm": 3300.0}),
    ("octo-x-rotor-out", {**WORLD, "seed": 4, "wind.seed": 9, "airframe.mass_kg": 8.7}),
]


def _compiled(flights=FLIGHTS):
    out = []
    for name, ov in flights:
        sc = octopid.load_scenario(name, {**DURATION, **ov})
        out.append((sc, sc.compile()))
    return out


@pytest.fixture(scope="module")
def flights():
    return _compiled()


@pytest.fixture(scope="module")
def batched(flights):
    bundles = [c.bundle for _, c in flights]
    hover = [c.meta["hover_speed_rad_s"] for _, c in flights]
    return batch.run_batch(bundles, hover, WARMUP_S)


def _single_accumulated(c):
    """One flight through loop.run_steps, single-threaded, with an accumulator."""
    b = c.bundle
    wk = new_work(b)
    acc = inflight.new_accumulator(WARMUP_S, c.meta["hover_speed_rad_s"])
    status = run_steps(spec_of(b), b, wk, log_buffers(0, int(c.meta["n_rotors"])), acc, b.n_steps + 1)
    return int(status), int(wk.iv[IV_STEP]), wk.s.copy(), wk.w.copy(), acc


def test_batch_equals_single_runs_bit_for_bit(flights, batched):
    outcomes = batched.outcome()
    assert "diverged" in outcomes and outcomes.count("ok") >= 4  # both kinds are covered
    for f, (sc, c) in enumerate(flights):
        res = octopid.simulate(sc)
        assert outcomes[f] == res.status
        assert batched.rows[f] == res.n
        assert batched.t_end_s[f] == res.t[-1]
        assert np.array_equal(batched.state[f], res.state[-1])
        status, rows, s, w, acc = _single_accumulated(c)
        assert (batched.status[f], batched.rows[f]) == (status, rows)
        assert np.array_equal(batched.state[f], s)
        assert np.array_equal(batched.rotor_speed[f], w)
        assert np.array_equal(batched.acc[f], acc)  # every accumulated metric, bit for bit
        m = batched.metrics()
        want = inflight.summarize(acc)
        for name in inflight.METRIC_NAMES:
            assert m[name][f] == want[name] or (np.isnan(m[name][f]) and np.isnan(want[name]))


def test_world_flights_batch_equals_single_runs():
    """Wind, turbulence, sensors, faults and the ground, each flight with its own seed."""
    flights = _compiled(WORLD_FLIGHTS)
    r = batch.run_batch([c.bundle for _, c in flights],
                        [c.meta["hover_speed_rad_s"] for _, c in flights], WARMUP_S, threads=2)
    outcomes = r.outcome()
    assert len(set(r.acc[:, inflight.ACC_SUM_E2])) == len(flights)  # the seeds matter
    for f, (sc, c) in enumerate(flights):
        status, rows, s, w, acc = _single_accumulated(c)
        assert (r.status[f], r.rows[f]) == (status, rows)
        assert np.array_equal(r.state[f], s) and np.array_equal(r.rotor_speed[f], w)
        assert np.array_equal(r.acc[f], acc)
        res = octopid.simulate(sc)
        assert outcomes[f] == res.status and r.rows[f] == res.n
        if res.status != "crashed":  # a crash ends at the touchdown state, after the last row
            assert np.array_equal(r.state[f], res.state[-1])
    assert outcomes.count("ok") >= 3 and outcomes[2] == "crashed"


@pytest.mark.parametrize("preset", ["helix-se3", "helix-lqr"])
def test_other_controller_kinds_batch_equals_single_runs(preset):
    """The batch is generic over the bundle: the SE(3) and LQR controllers fly in it too."""
    flights = _compiled([(preset, {"airframe.mass_kg": m, "initial.position_m.0": x})
                         for m, x in ((8.0, 0.0), (8.6, 0.3), (7.7, -0.2))])
    r = batch.run_batch([c.bundle for _, c in flights],
                        [c.meta["hover_speed_rad_s"] for _, c in flights], WARMUP_S)
    for f, (sc, c) in enumerate(flights):
        status, rows, s, w, acc = _single_accumulated(c)
        assert (r.status[f], r.rows[f]) == (status, rows)
        assert np.array_equal(r.state[f], s) and np.array_equal(r.acc[f], acc)
        assert np.array_equal(r.state[f], octopid.simulate(sc).state[-1])


def test_accumulated_error_matches_the_logged_flight(flights, batched):
    """The in-kernel RMS / max error is the one of the logged states (same definition)."""
    sc, _ = flights[0]
    res = octopid.simulate(sc)
    keep = res.t >= WARMUP_S
    e = np.linalg.norm(res.state[keep, :3] - res.ref[keep, :3], axis=1)
    m = batched.metrics()
    assert m["rms_3d_m"][0] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-12)
    assert m["max_3d_m"][0] == e.max()
    # the max tilt (the accumulator keeps the min of cos(phi) cos(theta), one acos at the end)
    # is the max over the logged rows of each row's tilt, bit for bit
    tilt = max(math.acos(min(max(math.cos(p) * math.cos(q), -1.0), 1.0))
               for p, q in res.state[:, 6:8].tolist())
    assert m["max_tilt_deg"][0] == math.degrees(tilt)
    assert tilt > 0.01  # the helix tilts the vehicle


@pytest.mark.parametrize("chunk, threads", [(None, 1), (2, 2), (3, None), (1, 2)])
def test_batch_does_not_depend_on_chunks_or_threads(flights, batched, chunk, threads):
    bundles = [c.bundle for _, c in flights]
    hover = [c.meta["hover_speed_rad_s"] for _, c in flights]
    again = batch.run_batch(bundles, hover, WARMUP_S, chunk=chunk, threads=threads)
    for name in batch.BatchResult._fields:
        assert np.array_equal(getattr(again, name), getattr(batched, name)), name


def test_flight_order_does_not_matter(flights, batched):
    order = [3, 0, 6, 2, 5, 1, 4]
    bundles = [flights[i][1].bundle for i in order]
    hover = [flights[i][1].meta["hover_speed_rad_s"] for i in order]
    r = batch.run_batch(bundles, hover, WARMUP_S, threads=2)
    assert np.array_equal(r.acc, batched.acc[order])
    assert np.array_equal(r.state, batched.state[order])


def test_stacked_bundle_has_every_bundle_field(flights):
    sb = batch.stack_bundles([c.bundle for _, c in flights])
    assert batch.StackedBundle._fields == octopid.kernel.bundle.Bundle._fields
    for name, v in zip(sb._fields, sb, strict=True):
        one = getattr(flights[0][1].bundle, name)
        assert v.shape[0] == len(flights)
        assert v.shape[1:] == np.shape(one), name
        assert v.flags.c_contiguous


def test_a_shape_change_is_a_clear_error():
    a = octopid.load_scenario("waypoints").compile().bundle
    pts = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]]
    b = octopid.load_scenario("waypoints", {"trajectory.points_m": pts,
                                            "trajectory.hold_s": 1.0}).compile().bundle
    assert a.traj.shape != b.traj.shape
    with pytest.raises(batch.BundleShapeError, match="'traj'.*flight 1") as exc:
        batch.stack_bundles([a, b])
    assert exc.value.field == "traj"


def test_traces_are_the_flights_the_batch_flew(flights, batched):
    sc, c = flights[2]  # the one that diverges
    (tr,) = batch.trace_flights([c.bundle], every=50)
    res = octopid.simulate(sc)
    assert tr.t[-1] == res.t[-1]  # the last step is always kept
    assert np.array_equal(tr.state[:-1], res.state[:-1:50][: tr.state.shape[0] - 1])
    assert np.array_equal(tr.state[-1], batched.state[2])


@pytest.mark.parametrize("name", ["hover", "paper-tuned-ins", "octo-x-rotor-out"])
def test_stacked_work_rows_have_the_single_flights_types_and_start(name):
    """``alloc_work(b, N)``: each row is a flight's own Work (same numba types, so the batch and
    the single run share one compiled loop), and ``init_work`` on a row gives ``new_work``'s
    initial condition; every field has its layout's shape."""
    from numba import typeof

    from octopid.kernel.env import row_of
    from octopid.kernel.work import Work, alloc_work, init_work

    b = octopid.load_scenario(name, ["timing.duration_s=0.5"]).compile().bundle
    one = new_work(b)
    stacked = alloc_work(b, 3)
    assert all(a.shape[0] == 3 and a.flags.c_contiguous for a in stacked)
    row = row_of(stacked, 2)
    init_work(b, row)
    assert typeof(row) == typeof(one)
    assert one.s.tolist() == b.x0.tolist() and one.w.shape == b.w0.shape
    assert one.ins.shape == b.ins_st0.shape and one.st.shape == b.st0.shape
    for name_, a, r in zip(Work._fields, one, stacked, strict=True):
        assert r[2].dtype == a.dtype and r[2].shape == a.shape, name_
        # the initial condition is init_work's (scratch is zero until a step writes it)
        assert np.array_equal(r[2], a, equal_nan=True), name_


@pytest.mark.parametrize("threads", [2, 3, 4])
def test_flight_shares_hand_out_every_flight_once_far_apart(threads):
    """The batch threads' scheduler (``batch.FlightShares``): in any order of requests every
    flight is handed out exactly once, in blocks, and each thread starts at the front of its
    own contiguous share (flights far apart in the stacked work arrays)."""
    rng = np.random.default_rng(threads)
    for n in [*range(1, 40), 100, 1000]:
        k = min(threads, n)
        shares = batch.FlightShares(n, k)
        firsts = [shares.take(j) for j in range(k)]
        assert [f[0] for f in firsts] == [j * n // k for j in range(k)]
        got = [range(*f) for f in firsts]
        active = list(range(k))
        while active:
            j = int(rng.choice(active))
            block = shares.take(j)
            if block is None:
                active.remove(j)
                continue
            assert block[0] < block[1] <= n
            got.append(range(*block))
        flown = sorted(f for r in got for f in r)
        assert flown == list(range(n))
        assert shares.take(0) is None


@pytest.mark.parametrize("name, overrides", [
    ("paper", []),
    ("octo-x-rotor-out", []),
    ("paper-tuned-ins", []),
    ("paper-tuned-noisy", ["wind.turbulence='light'"]),
])
def test_a_single_flight_starts_as_the_compiled_init_work_starts_it(name, overrides):
    """``work.new_work`` starts a single flight in numpy (``WORK_START``) so that a first run
    does not compile ``init_work``; the batch and the gym reset flights with the compiled
    ``init_work``.  Both must leave every work array with the same bits, after any flight."""
    from octopid.kernel.work import WORK_START, Work, alloc_work, init_work

    b = octopid.load_scenario(name, ["timing.duration_s=0.5", *overrides]).compile().bundle
    one = new_work(b)
    run_steps(spec_of(b), b, one, log_buffers(0, len(one.w)),
              np.zeros(0), b.n_steps + 1)  # a flight: every array holds something else
    again = Work(*(a.copy() for a in one))
    init_work(b, again)
    fresh = alloc_work(b)
    init_work(b, fresh)
    started = new_work(b)
    named = {field for field, _ in WORK_START}
    for field in Work._fields:
        got = getattr(started, field)
        assert got.dtype == getattr(fresh, field).dtype
        assert got.tobytes() == getattr(fresh, field).tobytes(), field
        if field in named:  # the reset of a flown flight too
            assert got.tobytes() == getattr(again, field).tobytes(), field
