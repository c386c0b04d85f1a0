"""sweep_speeds: continuation, bisection, resumption, executors, SweepResult.

The orchestration is tested with a cheap deterministic stand-in for optimize_gait whose
feasible range is known exactly ([LOW, HIGH]); it returns real GaitSolution objects so
that saving and warm-start loading go through the real code.
"""

import csv
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bipedopt.exceptions import ChoiceError, ParameterError
from bipedopt.gait.transcription import Knots
from bipedopt.optimize.sweep import Origin, SweepPoint, SweepResult, plot_sweeps, sweep_speeds
from bipedopt.optimize.sweep.continuation import SEED_STARTS
from bipedopt.solution import GaitSolution

LOW, HIGH = 0.315, 0.782  # [m/s] the stand-in's feasible range
CALLS = "BIPEDOPT_TEST_CALLS"  # file where the stand-in logs every solve


def fake_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None, starts=1):
    """Feasible iff LOW <= v <= HIGH; cost (v - 0.4)^2 + 1; logs the call."""
    log = os.environ.get(CALLS)
    if log:
        with open(log, "a") as f:
            f.write(f"{v:.9f} {'warm' if initial_guess is not None else 'cold'}\n")
    stop = os.environ.get("BIPEDOPT_TEST_STOP_AFTER")
    if stop and log and len(Path(log).read_text().splitlines()) > int(stop):
        raise KeyboardInterrupt
    feasible = LOW <= v <= HIGH
    scale = 0.9 if feasible else 1.0 + abs(v - (LOW + HIGH) / 2)
    if os.environ.get("BIPEDOPT_TEST_NEAR"):  # infeasible, but only just, everywhere
        scale = 0.9 if feasible else 1.05
    slope = os.environ.get("BIPEDOPT_TEST_SLOPE")  # λ* growing away from the range
    if slope and not feasible:
        scale = 1.0 + float(slope) * min(abs(v - LOW), abs(v - HIGH))
    # "lo hi [clo chi]": warm solves fail in (lo, hi), cold ones in (clo, chi)
    flaky = [float(b) for b in os.environ.get("BIPEDOPT_TEST_FLAKY", "").split()]
    failed = bool(flaky) and (flaky[0] < v < flaky[1] if initial_guess is not None
                              else len(flaky) > 2 and flaky[2] < v < flaky[3])
    if failed:
        feasible, scale = False, 0.9
    n = 3
    return GaitSolution(
        gait=gait, speed=v, message="fake",
        status="optimal" if feasible else ("failed" if failed else "infeasible"),
        cost=(v - 0.4) ** 2 + 1.0, step_length=0.3 + 0.2 * v, duration=(0.3 + 0.2 * v) / v,
        ds_duration=0.1, limit_scale=scale, violated=[] if feasible else ["torque"],
        t=np.linspace(0, 1, n), q=np.zeros((n, 9)), v=np.zeros((n, 9)), a=np.zeros((n, 9)),
        tau=np.zeros((n, 6)), phase=np.array(["ss"] * n), foot_wrench={"left": np.zeros((n, 3)),
                                                                       "right": np.zeros((n, 3))},
        impulses=[], margins={"torque": (0.0 if feasible else -0.1, "ss[0]")},
        stats={"iterations": 1}, knots=Knots(3, 3), x=np.zeros(3))


def _calls(path: Path) -> list[str]:
    return path.read_text().split("\n")[:-1] if path.exists() else []


@pytest.fixture
def call_log(tmp_path, monkeypatch):
    path = tmp_path / "calls.txt"
    monkeypatch.setenv(CALLS, str(path))
    return path


SPEEDS = np.round(np.arange(0.2, 0.95, 0.05), 6)


def test_sweep_finds_the_range_and_bisects_its_ends(call_log):
    res = sweep_speeds("heel-toe", SPEEDS, resolution=0.005, solver=fake_solver,
                       progress=False, chain_length=6)
    (lo, hi), = res.feasible_intervals()
    assert LOW <= lo <= LOW + 0.005 and HIGH - 0.005 <= hi <= HIGH
    ends = res.binding_at_ends()
    assert [e["end"] for e in ends] == ["low", "high"]
    assert all(e["families"] == ["torque"] for e in ends)
    assert ends[0]["beyond"] < lo and ends[1]["beyond"] > hi
    assert set(np.round(SPEEDS, 9)) <= set(np.round(res.speeds, 9))
    # continuation: only the middle of each chain (and restarts) start cold
    cold = [c for c in _calls(call_log) if c.endswith("cold")]
    warm = [c for c in _calls(call_log) if c.endswith("warm")]
    assert len(warm) > len(cold)


def test_a_range_end_is_bisected_once_the_chains_around_it_are_done():
    """Without polish the chains' records are final, so a range end's bisection is
    submitted as soon as every chain holding a speed of it (from one side to the other)
    is done -- on a pool it then runs beside the last chains -- and only once."""
    from bipedopt.optimize.sweep import SweepPoint, _bisection_units, _run_bisection

    chains = [[0.2, 0.25, 0.3], [0.35, 0.4, 0.45], [0.5, 0.55]]
    status = {0.2: "infeasible", 0.25: "optimal", 0.3: "optimal", 0.35: "failed",
              0.4: "infeasible", 0.45: "infeasible", 0.5: "optimal", 0.55: "optimal"}

    def records(done):
        return [SweepPoint(v, status[v], 1.0, 0.3, 0.1, 0.9, [], Origin.WARM, 0.1, 1)
                for i in done for v in chains[i]]

    started: set = set()

    def units(done):
        out = _bisection_units("heel-toe", records(done), chains, set(done), started, 0.005,
                               None, None, "out.csv", fake_solver)
        assert all(fn is _run_bisection for fn, _ in out)
        return [(args[1], args[2], args[3]) for _, args in out]

    assert units([0]) == [(0.2, 0.25, False)]  # inside the first chain
    assert units([0]) == []  # once
    # 0.3 -> 0.4 across the failed 0.35: needs the second chain; 0.45 -> 0.5 the third
    assert units([0, 1]) == [(0.3, 0.4, True)]
    assert units([0, 1, 2]) == [(0.45, 0.5, False)]


def test_resumption_keeps_every_point_and_solves_none_twice(tmp_path, monkeypatch):
    from collections import Counter

    def counts(log):
        return Counter(round(float(c.split()[0]), 6) for c in _calls(log))

    ref_log, run_log = tmp_path / "ref.txt", tmp_path / "run.txt"
    monkeypatch.setenv(CALLS, str(ref_log))
    reference = sweep_speeds("flat-foot", SPEEDS, resolution=0.01, solver=fake_solver,
                             progress=False, chain_length=6)
    out = tmp_path / "sweep.csv"
    monkeypatch.setenv(CALLS, str(run_log))
    monkeypatch.setenv("BIPEDOPT_TEST_STOP_AFTER", "7")  # Ctrl-C during the 8th solve
    partial = sweep_speeds("flat-foot", SPEEDS, resolution=0.01, solver=fake_solver,
                           out=out, progress=False, chain_length=6)
    kept = SweepResult.load(out).points
    assert partial.missing and len(kept) >= 4  # finished points kept, missing ones named
    assert {p.speed for p in partial.points} == {p.speed for p in kept}
    monkeypatch.delenv("BIPEDOPT_TEST_STOP_AFTER")
    full = sweep_speeds("flat-foot", SPEEDS, resolution=0.01, solver=fake_solver, out=out,
                        progress=False, chain_length=6)
    assert full.feasible_intervals() == reference.feasible_intervals()
    np.testing.assert_array_equal(full.speeds, reference.speeds)
    np.testing.assert_array_equal(full.cost, reference.cost)
    # the two runs together solved each speed as often as one uninterrupted run, except
    # the single solve that was interrupted
    extra = counts(run_log) - counts(ref_log)
    assert sum(extra.values()) == 1 and not (counts(ref_log) - counts(run_log))
    stored = SweepResult.load(out).points
    assert len(stored) == len({round(p.speed, 9) for p in stored})  # no duplicate rows


def _near_sweep(monkeypatch, out=None, resolution=None):
    """Stand-in just infeasible (λ* = 1.05) outside its range; one chain, seeded at 0.55."""
    monkeypatch.setenv("BIPEDOPT_TEST_NEAR", "1")
    options = []

    def solver(v, gait, *, initial_guess=None, options_=options, **kw):
        opts = kw.pop("options", None)
        if opts is not None:
            options_.append((round(v, 6), initial_guess is None, opts))
        return fake_solver(v, gait, initial_guess=initial_guess, options=opts, **kw)

    res = sweep_speeds("flat-foot", SPEEDS, resolution=resolution, solver=solver, out=out,
                       progress=False, chain_length=len(SPEEDS))
    return res, options


def test_near_infeasible_speeds_are_restarted_and_say_so(call_log, monkeypatch):
    """The first speed found (just) infeasible from its neighbour is retried cold; the
    next ones, no easier (same λ*), only warm from the walk's last optimal gait. The
    record counts every attempt and says that the retries found nothing better."""
    res, options = _near_sweep(monkeypatch)
    cold = sorted(float(c.split()[0]) for c in _calls(call_log) if c.endswith("cold"))
    first_out = [0.3, 0.8]  # the first speeds outside [LOW, HIGH] down and up from 0.55
    assert cold == pytest.approx(sorted([SPEEDS[len(SPEEDS) // 2], *first_out]))
    # a walk's cold restart: λ* first, no fallback homotopy
    assert all(o.scale_first and o.homotopy == () for _, c, o in options if c)
    assert all(o.scale_first for _, c, o in options if not c)  # the retries: λ* first
    outside = [v for v in SPEEDS if not LOW <= v <= HIGH]
    by_speed = {round(p.speed, 6): p for p in res.points}
    for v in outside:
        p = by_speed[round(v, 6)]
        # the first: warm + cold; the next: warm + retry from the walk's last optimal gait
        assert p.origin is Origin.WARM and p.restarts == (1 if v in first_out else 0)
        assert p.attempts == 2 and p.iterations == 2
        assert p.start == pytest.approx(v + (0.05 if v < 0.55 else -0.05))  # its neighbour


def test_a_bisection_restarts_cold_cost_first_then_limit_scale_first(call_log, monkeypatch):
    """At an infeasible bisection speed: the cost first (no fallback: the warm attempt gave
    λ*), then λ* first; neither with the fallback homotopy."""
    res, options = _near_sweep(monkeypatch, resolution=0.02)
    bisected = {round(p.speed, 6) for p in res.points if p.origin is Origin.BISECTION}
    infeasible = sorted(v for v in bisected if not LOW <= v <= HIGH)
    assert infeasible == [0.3125, 0.7875]  # outside the stand-in's range [0.315, 0.782]
    for v in infeasible:
        cold = [o for speed, c, o in options if c and speed == v]
        assert [o.scale_first for o in cold] == [False, True]
        assert not cold[0].fallback and all(o.homotopy == () for o in cold)
        point = next(p for p in res.points if round(p.speed, 6) == v)
        assert point.origin is Origin.BISECTION and point.iterations == 3
        assert (point.attempts, point.restarts) == (3, 2)


def test_cold_restarts_toward_a_range_need_a_lower_limit_scale(call_log, monkeypatch):
    """Above the range, λ* = 1 + 0.4 (v - HIGH). Seeded at 0.90 m/s, the walk up (away
    from the range) restarts cold once; the walk down (toward it) again only where λ*
    has fallen by more than RESTART_GAIN (0.03) below the last failed restart's."""
    monkeypatch.setenv("BIPEDOPT_TEST_SLOPE", "0.4")
    speeds = np.round(np.arange(0.80, 1.0001, 0.01), 6)
    sweep_speeds("flat-foot", speeds, resolution=None, solver=fake_solver, progress=False,
                 chain_length=len(speeds))
    cold = sorted(float(c.split()[0]) for c in _calls(call_log) if c.endswith("cold"))
    # seed 0.90; up: 0.91 (λ* 1.0512); down: 0.89 (1.0432), then 0.81 (1.0112 < 1.0132)
    assert cold == pytest.approx([0.81, 0.89, 0.90, 0.91])


def test_failed_speeds_are_always_restarted(call_log, monkeypatch):
    """Warm solves fail (λ* = 0.9: feasible) on 0.42-0.63 m/s, inside the range, and the
    cold one at 0.5 m/s too. Each failed speed is restarted cold, also after a failed
    restart at a speed with the same λ* (a failure says nothing about feasibility)."""
    monkeypatch.setenv("BIPEDOPT_TEST_FLAKY", "0.42 0.63 0.48 0.52")
    res = sweep_speeds("flat-foot", SPEEDS, resolution=None, solver=fake_solver,
                       progress=False, chain_length=len(SPEEDS))
    by_speed = {round(p.speed, 6): p for p in res.points}
    assert by_speed[0.5].status == "failed" and by_speed[0.5].origin is Origin.WARM
    assert by_speed[0.5].restarts == 1
    for v in (0.45, 0.6):  # seeded at 0.55: 0.45 comes after 0.5 in the walk down
        assert by_speed[v].status == "optimal" and by_speed[v].origin is Origin.RESTART


def test_a_failed_seed_is_solved_again_from_its_neighbours(tmp_path, call_log, monkeypatch):
    """The cold solve at the chain's seed (0.55 m/s) fails; after the walks it is solved
    warm from their first speeds, once (not again when the sweep is re-run)."""
    monkeypatch.setenv("BIPEDOPT_TEST_FLAKY", "0 0 0.54 0.56")  # only cold at 0.55 fails
    out = tmp_path / "sweep.csv"
    res = sweep_speeds("flat-foot", SPEEDS, resolution=None, solver=fake_solver, out=out,
                       progress=False, chain_length=len(SPEEDS))
    seed = next(p for p in res.points if abs(p.speed - 0.55) < 1e-9)
    assert seed.status == "optimal" and seed.origin is Origin.SEED_RETRY
    n = len(_calls(call_log))
    again = sweep_speeds("flat-foot", SPEEDS, resolution=None, solver=fake_solver, out=out,
                         progress=False, chain_length=len(SPEEDS))
    assert len(_calls(call_log)) == n  # nothing solved twice
    np.testing.assert_array_equal(again.cost, res.cost)


def test_restart_rule_survives_resumption(tmp_path, monkeypatch):
    """Killed mid-way and re-run, the sweep restarts exactly the speeds an uninterrupted
    run restarts (the walk's state is rebuilt from the stored records)."""
    ref_log, run_log = tmp_path / "ref.txt", tmp_path / "run.txt"
    monkeypatch.setenv(CALLS, str(ref_log))
    _near_sweep(monkeypatch)
    monkeypatch.setenv(CALLS, str(run_log))
    monkeypatch.setenv("BIPEDOPT_TEST_STOP_AFTER", "17")  # after 0.3 m/s restarted cold
    out = tmp_path / "sweep.csv"
    _near_sweep(monkeypatch, out)
    monkeypatch.delenv("BIPEDOPT_TEST_STOP_AFTER")
    _near_sweep(monkeypatch, out)
    ref, run = _calls(ref_log), _calls(run_log)
    assert sorted(c for c in ref if c.endswith("cold")) == \
        sorted(set(c for c in run if c.endswith("cold")))


def test_same_result_with_a_process_pool(call_log):
    serial = sweep_speeds("heel-toe", SPEEDS, resolution=0.01, solver=fake_solver,
                          progress=False, chain_length=5)
    with ProcessPoolExecutor(max_workers=2) as pool:
        parallel = sweep_speeds("heel-toe", SPEEDS, resolution=0.01, solver=fake_solver,
                                progress=False, chain_length=5, executor=pool)
    assert parallel.feasible_intervals() == serial.feasible_intervals()
    np.testing.assert_array_equal(parallel.speeds, serial.speeds)
    np.testing.assert_array_equal(parallel.cost, serial.cost)


def test_priority_pool_runs_bisections_first_and_feeds_its_slots():
    """Units wait in the wrapper, not in the pool: a later bisection overtakes chains.

    One slot over a one-thread pool: while a first unit holds the slot, two chain units
    and then a bisection are submitted; the bisection runs next, then the chains in
    submission order. A cancelled waiting unit never runs; an error reaches its future.
    """
    import threading
    from concurrent.futures import CancelledError, ThreadPoolExecutor

    from bipedopt.optimize.sweep import _PriorityPool, _unit_priority

    order, gate = [], threading.Event()

    def _run_chain(name):
        order.append(name)
        return name

    def _run_bisection(name):
        order.append(name)
        return name

    def hold():
        gate.wait(10)
        return "held"

    def fail():
        raise ValueError("unit failed")

    with _PriorityPool(ThreadPoolExecutor(max_workers=1), 1, _unit_priority) as pool:
        first = pool.submit(hold)
        chains = [pool.submit(_run_chain, f"chain {k}") for k in range(2)]
        dropped = pool.submit(_run_chain, "dropped")
        bisection = pool.submit(_run_bisection, "bisection")
        broken = pool.submit(fail)
        assert dropped.cancel() and not any(f.done() for f in (*chains, bisection))
        gate.set()
        assert first.result(10) == "held" and bisection.result(10) == "bisection"
        assert [f.result(10) for f in chains] == ["chain 0", "chain 1"]
        with pytest.raises(ValueError, match="unit failed"):
            broken.result(10)
        with pytest.raises(CancelledError):
            dropped.result(0)
    assert order == ["bisection", "chain 0", "chain 1"]


def test_priority_pool_lets_the_gaits_take_turns():
    """Two gaits' chains, one gait's all submitted first, run alternately by gait."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from bipedopt.optimize.sweep import _PriorityPool, _unit_priority

    order, gate = [], threading.Event()

    def _run_chain(gait, k):
        order.append((gait, k))

    def hold():
        gate.wait(10)

    with _PriorityPool(ThreadPoolExecutor(max_workers=1), 1, _unit_priority) as pool:
        pool.submit(hold)
        futures = [pool.submit(_run_chain, gait, k)
                   for gait in ("heel-toe", "flat-foot") for k in range(3)]
        gate.set()
        for f in futures:
            f.result(10)
    assert order == [("heel-toe", 0), ("flat-foot", 0), ("heel-toe", 1), ("flat-foot", 1),
                     ("heel-toe", 2), ("flat-foot", 2)]


@pytest.mark.slow
def test_same_result_with_a_dask_local_cluster(call_log):
    distributed = pytest.importorskip("dask.distributed")
    serial = sweep_speeds("heel-toe", SPEEDS, resolution=0.01, solver=fake_solver,
                          progress=False, chain_length=5)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        res = sweep_speeds("heel-toe", SPEEDS, resolution=0.01, solver=fake_solver,
                           progress=False, chain_length=5, executor=client.get_executor())
    assert res.feasible_intervals() == serial.feasible_intervals()
    np.testing.assert_array_equal(res.cost, serial.cost)


def _point(v, status):
    return SweepPoint(v, status, 1.0, 0.3, 0.1, 0.9 if status == "optimal" else 1.2,
                      [] if status == "optimal" else ["power"], "seed", 0.0, 1)


def test_feasible_intervals_on_synthetic_data():
    pattern = "iooxooofo"  # i infeasible, o optimal, f failed, x infeasible
    status = {"o": "optimal", "i": "infeasible", "x": "infeasible", "f": "failed"}
    res = SweepResult("heel-toe", None, [_point(0.1 * (k + 1), status[c])
                                         for k, c in enumerate(pattern)])
    got = [(round(a, 6), round(b, 6)) for a, b in res.feasible_intervals()]
    assert got == [(0.2, 0.3), (0.5, 0.7), (0.9, 0.9)]
    ends = res.binding_at_ends()
    assert ends[0] == {"speed": 0.2, "end": "low", "families": ["power"], "beyond": 0.1,
                       "failed": []}
    # 0.8 failed (not certified): the 0.7 end looks on to the next infeasible speed
    assert ends[3]["speed"] == pytest.approx(0.7) and ends[3]["failed"] == [pytest.approx(0.8)]
    assert ends[3]["beyond"] is None and ends[3]["families"] == []  # none: own (optimal) binding
    assert ends[-1]["beyond"] is None  # the list ends there
    assert SweepResult("heel-toe", None, []).feasible_intervals() == []


def test_a_sweep_prints_as_its_counts_ranges_and_ending():
    """repr: the speeds by status, the feasible intervals and how the sweep ended, in a
    line (the dataclass's own repr printed every point's every field)."""
    pattern = "iooxooofo"
    status = {"o": "optimal", "i": "infeasible", "x": "infeasible", "f": "failed"}
    res = SweepResult("heel-toe", None, [_point(0.1 * (k + 1), status[c])
                                         for k, c in enumerate(pattern)],
                      missing=[1.0], relaxation_rounds=3, relaxed_to_fixed_point=True)
    assert repr(res) == ("SweepResult('heel-toe', 9 speeds: 6 optimal, 2 infeasible, "
                         "1 failed; feasible [0.200, 0.300], [0.500, 0.700], [0.900, 0.900]; "
                         "relaxed in 3 rounds to its fixed point; 1 speed missing)")
    assert repr(SweepResult("flat-foot", None, [], interrupted=True)) == (
        "SweepResult('flat-foot', 0 speeds: none; feasible nowhere; interrupted)")
    p = res.points[1]
    assert repr(p) == (f"SweepPoint(v=0.200 m/s, optimal, cost={p.cost:.1f}, "
                       f"limit_scale={p.limit_scale:.3f}, {p.source})")


def test_csv_and_json_round_trip(tmp_path):
    relaxed = replace(_point(0.35, "optimal"), origin=Origin.RELAX, start=0.3,
                      start_cost=1.0000000000000002, relax_round=2)
    restarted = replace(_point(0.4, "infeasible"), origin=Origin.WARM, start=0.35,
                        attempts=3, restarts=1)
    res = SweepResult("flat-foot", {"ss": 4, "ds": 2},
                      [_point(0.3, "optimal"), relaxed, restarted], relaxation_rounds=2,
                      relaxed_to_fixed_point=True)
    for path in (res.to_csv(tmp_path / "s.csv"), res.to_json(tmp_path / "s.json")):
        back = SweepResult.load(path)
        assert back.points == res.points
        assert back.relaxation_rounds == 2  # (a CSV: its last relaxation round)
    assert SweepResult.load(tmp_path / "s.json").relaxed_to_fixed_point is True
    with open(tmp_path / "s.csv") as f:  # the source column says it in words
        sources = [r["source"] for r in csv.DictReader(f)]
    assert sources == ["seed", "relax 2 from 0.300000", "warm from 0.350000 (3 attempts, 1 cold)"]


OLD_CSV = """\
gait,speed,status,cost,step_length,ds_duration,limit_scale,binding,source,seconds,iterations
heel-toe,0.3,optimal,1.01,0.36,0.1,0.9,,seed,2.0,30
heel-toe,0.35,optimal,1.0025,0.37,0.1,0.9,,up,1.0,5
heel-toe,0.4,infeasible,1.5,0.38,0.1,1.05,torque,up (restart tried),3.0,9
heel-toe,0.45,optimal,1.0025,0.39,0.1,0.9,,restart,4.0,12
heel-toe,0.5,optimal,1.01,0.4,0.1,0.9,,polish1 0.450000 (back),1.0,4
heel-toe,0.25,failed,1.02,0.35,0.1,0.9,,down (retry tried),2.0,8
heel-toe,0.55,optimal,1.0225,0.41,0.1,0.9,,seed retry,1.0,4
heel-toe,0.3125,infeasible,1.0,0.36,0.1,1.01,torque,bisect (restart tried),3.0,9
"""


def test_a_csv_without_the_typed_columns_loads_from_its_source_words(tmp_path):
    path = tmp_path / "old.csv"
    path.write_text(OLD_CSV)
    res = SweepResult.load(path)
    got = {round(p.speed, 6): (p.origin, p.attempts, p.restarts, p.start, p.relax_round)
           for p in res.points}
    assert got == {0.3: (Origin.SEED, 1, 0, None, 0), 0.35: (Origin.WARM, 1, 0, None, 0),
                   0.4: (Origin.WARM, 2, 1, None, 0), 0.45: (Origin.RESTART, 1, 0, None, 0),
                   0.5: (Origin.RELAX, 1, 0, 0.45, 1), 0.25: (Origin.WARM, 2, 0, None, 0),
                   0.55: (Origin.SEED_RETRY, 1, 0, None, 0),
                   0.3125: (Origin.BISECTION, 2, 1, None, 0)}
    assert res.relaxation_rounds == 1
    assert res.feasible_intervals() == [(0.3, 0.3), (0.35, 0.35), (0.45, 0.55)]
    # a sweep's store opening it rewrites it with the typed columns, the records kept
    from bipedopt.optimize.sweep import COLUMNS
    from bipedopt.optimize.sweep.store import _Store

    _Store(path, "heel-toe")
    assert path.read_text().splitlines()[0] == ",".join(["gait", *COLUMNS])
    assert SweepResult.load(path).points == res.points
    path.write_text(OLD_CSV.replace("seed retry", "guessed"))
    with pytest.raises(ParameterError, match=r"source = 'guessed' is invalid.*'seed retry'"):
        SweepResult.load(path)


def test_plot_sweeps_draws_one_line_per_gait(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    a = SweepResult("flat-foot", None, [_point(0.3, "optimal"), _point(0.4, "optimal")])
    b = SweepResult("heel-toe", None, [_point(0.5, "optimal"), _point(0.6, "infeasible")])
    fig = plot_sweeps([a, b], path=tmp_path / "fig8.png")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["flat-foot", "heel-toe"]
    assert "speed" in ax.get_xlabel() and "(8)" in ax.get_ylabel()
    assert (tmp_path / "fig8.png").stat().st_size > 1000


@pytest.mark.parametrize(("speeds", "match"), [([], "non-empty"), ([0.3, -0.1], "> 0"),
                                               ([0.3, math.nan], "finite")])
def test_bad_speeds_are_clear_errors(speeds, match):
    with pytest.raises(ParameterError, match=match):
        sweep_speeds("heel-toe", speeds, solver=fake_solver, progress=False)


def test_unknown_gait_is_a_clear_error():
    with pytest.raises(ChoiceError, match=r"unknown gait 'hopping'"):
        sweep_speeds("hopping", [0.5], solver=fake_solver, progress=False)


def test_cli_sweep_bad_range_is_a_one_line_error(capsys):
    from bipedopt.cli import main

    assert main(["sweep", "--from", "0.5", "--to", "0.2", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "bad speed range --from 0.5 --to 0.2" in err and "Traceback" not in err


def test_cli_sweep_unknown_gait_is_a_one_line_error(capsys):
    from bipedopt.cli import main

    assert main(["sweep", "--gait", "hopping", "--from", "0.3", "--to", "0.3", "--quiet"]) == 1
    assert "unknown gait 'hopping'" in capsys.readouterr().err


def dying_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None, starts=1):
    """The stand-in, except that the worker process dies at high speed (like an OOM kill)."""
    if v > 0.6:
        os._exit(1)
    return fake_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess)


def test_a_dead_worker_is_a_clear_error_and_keeps_the_finished_points(tmp_path):
    from bipedopt.optimize.sweep import SweepWorkerError

    out = tmp_path / "sweep.csv"
    speeds = [0.3, 0.35, 0.4, 0.7, 0.75]
    with ProcessPoolExecutor(max_workers=1) as pool, \
            pytest.raises(SweepWorkerError, match=r"worker died.*re-run the same command"):
        sweep_speeds("heel-toe", speeds, solver=dying_solver, out=out, progress=False,
                     chain_length=3, executor=pool)
    kept = SweepResult.load(out).points
    assert {round(p.speed, 6) for p in kept} == {0.3, 0.35, 0.4}


def test_problem_cache_is_bounded(monkeypatch):
    from bipedopt.optimize import cache as solve
    from bipedopt.optimize.problem import ProblemOptions

    monkeypatch.setattr(solve, "CACHE_SIZE", 2)
    monkeypatch.setattr(solve, "_CACHE", type(solve._CACHE)())
    opts = ProblemOptions(lifted=False, nodes_per_interval=2, ds_nodes_per_interval=2)
    first = solve.cached_problem(None, "heel-toe", (3, 3), "paper", opts)
    assert solve.cached_problem(None, "heel-toe", (3, 3), "paper", opts) is first
    solve.cached_problem(None, "heel-toe", (4, 3), "paper", opts)
    solve.cached_problem(None, "heel-toe", (5, 3), "paper", opts)
    assert len(solve._CACHE) == 2
    assert solve.cached_problem(None, "heel-toe", (3, 3), "paper", opts) is not first  # evicted


def holey_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None, starts=1):
    """The stand-in with a failed (uncertified) speed inside the feasible range."""
    sol = fake_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess)
    if abs(v - 0.5) < 1e-9:
        sol.status = "failed"
    return sol


def test_failed_speeds_are_holes_not_range_ends():
    res = sweep_speeds("heel-toe", SPEEDS, resolution=0.01, solver=holey_solver,
                       progress=False, chain_length=6)
    bisected = [p.speed for p in res.points if p.origin is Origin.BISECTION]
    assert bisected and all(v < 0.35 or v > 0.75 for v in bisected)  # only the outer ends
    ends = [e for e in res.binding_at_ends() if e["failed"]]
    assert ends and all(e["failed"] == [pytest.approx(0.5)] for e in ends)


def test_cli_sweeps_several_gaits_on_one_pool_with_the_sequential_result(tmp_path, monkeypatch,
                                                                         capsys):
    """--jobs 2 with two gaits shares one process pool between the gaits (threads submit
    their chains to it); the points equal a sequential sweep's."""
    from bipedopt.cli import main
    from bipedopt.optimize.sweep import continuation

    # (where sweep_speeds looks it up; forked workers see it)
    monkeypatch.setattr(continuation, "_default_solver", lambda: fake_solver)
    args = ["sweep", "--gait", "heel-toe", "flat-foot", "--from", "0.2", "--to", "0.9",
            "--step", "0.05", "--quiet"]
    assert main([*args, "--jobs", "2", "--out", str(tmp_path / "pool.csv")]) == 0
    assert main([*args, "--jobs", "1", "--out", str(tmp_path / "seq.csv")]) == 0
    for gait in ("heel-toe", "flat-foot"):
        pool = SweepResult.load(tmp_path / "pool.csv", gait)
        seq = SweepResult.load(tmp_path / "seq.csv", gait)
        assert pool.feasible_intervals() == seq.feasible_intervals() != []
        np.testing.assert_array_equal(pool.speeds, seq.speeds)
        np.testing.assert_array_equal(pool.cost, seq.cost)
    out = capsys.readouterr().out
    # round 1 relaxes the chain; round 2 the speeds next to the bisected ones
    assert out.count(": feasible [") == 4 and out.count("(relaxed in 2 rounds)") == 4
    assert main([*args, "--gait", "heel-toe", "--no-relax", "--out",
                 str(tmp_path / "plain.csv")]) == 0
    assert "relaxed" not in capsys.readouterr().out
    plain = SweepResult.load(tmp_path / "plain.csv")
    assert plain.relaxation_rounds is None and plain.feasible_intervals() != []


def test_cli_says_what_stops_each_range_end_and_which_end_is_the_swept_list_s():
    """An end followed by an infeasible speed names it and its violated families; an end
    at the first or last speed swept says so, with its own binding families (it was
    printed as if it were a range end of the gait)."""
    from bipedopt.cli import _end_line

    pattern = "ooxfi"  # optimal 0.1-0.2, infeasible 0.3, failed 0.4, infeasible 0.5
    status = {"o": "optimal", "i": "infeasible", "x": "infeasible", "f": "failed"}
    res = SweepResult("heel-toe", None, [_point(0.1 * (k + 1), status[c])
                                         for k, c in enumerate(pattern)])
    low, high = (_end_line(e) for e in res.binding_at_ends())
    # (the stand-in points: an optimal one binds nothing, an infeasible one "power")
    assert low == "  low end 0.1000 m/s: the first speed swept, optimal (binding there: -)"
    assert high == "  high end 0.2000 m/s: 0.3000 m/s is infeasible (power)"
    gap = SweepResult("heel-toe", None, [_point(0.1, "optimal"), _point(0.2, "failed"),
                                         _point(0.3, "infeasible")])
    assert _end_line(gap.binding_at_ends()[1]) == (
        "  high end 0.1000 m/s: 0.3000 m/s is infeasible (power); failed between: 0.2000 m/s")


def branch_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None, starts=1):
    """A two-branch stand-in: a cold solve lands on branch 1 (cost + 0.5) at v >= 0.5 and
    on branch 0 below; a warm solve stays on its guess's branch (stored in ds_duration)."""
    sol = fake_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess)
    if initial_guess is not None:
        branch = round((initial_guess.ds_duration - 0.1) / 0.1)
    else:
        branch = int(v >= 0.5)
    sol.ds_duration = 0.1 + 0.1 * branch
    sol.cost += 0.5 * branch
    return sol


def _branches(res):
    ok = res.status == "optimal"
    return np.round((res.ds_duration[ok] - 0.1) / 0.1).astype(int)


def _improvable(res, solver) -> list[float]:
    """The speeds of ``res`` that a warm solve from an optimal neighbour's record improves:
    optimal where the record is not, or cheaper by more than 0.1 %.

    The stand-ins read only a guess's speed, cost, status and branch (ds_duration).
    """
    out = []
    for k, p in enumerate(res.points):
        for n in res.points[max(k - 1, 0):k] + res.points[k + 1:k + 2]:
            if n.status == "optimal" and _improves(solver, p, n):
                out.append(p.speed)
    return out


def _improves(solver, p: SweepPoint, start: SweepPoint) -> bool:
    """Whether a warm solve of ``p``'s speed from the record ``start`` beats ``p``: optimal
    where ``p`` is not, or cheaper by more than 0.1 %."""
    from types import SimpleNamespace

    guess = SimpleNamespace(speed=start.speed, cost=start.cost, status=start.status,
                            ds_duration=start.ds_duration)
    sol = solver(p.speed, "heel-toe", initial_guess=guess)
    return sol.status == "optimal" and (p.status != "optimal" or
                                        sol.cost < p.cost - 1e-3 * abs(p.cost))


def _records(res) -> list[SweepPoint]:
    """The points of ``res`` but their seconds (wall time)."""
    return [replace(p, seconds=0.0) for p in res.points]


def starts_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None,
                  starts=1):
    """The two-branch stand-in (:func:`branch_solver`), where a cold solve from more than
    one start lands on branch 0 (the cheaper) at every speed; logs ``starts`` of the call."""
    sol = branch_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess)
    if initial_guess is None and starts > 1:
        sol.ds_duration, sol.cost = 0.1, sol.cost - 0.5 * round((sol.ds_duration - 0.1) / 0.1)
    with open(os.environ[CALLS] + ".starts", "a") as f:
        f.write(f"{v:.9f} {'warm' if initial_guess is not None else 'cold'} {starts}\n")
    return sol


@pytest.mark.parametrize("seed_starts", [1, 3, SEED_STARTS])
def test_each_chain_seed_and_only_it_is_solved_from_the_built_in_starts(call_log,
                                                                        seed_starts):
    """Chains of 5 speeds seeded at 0.3, 0.55 and 0.8 m/s, no relaxation: the solver is
    asked for ``starts=seed_starts`` at the three seeds (cold) and for one start at every
    other speed. From one start the chains seeded at 0.55 and 0.8 follow the costlier
    branch; from more, every chain follows the cheaper one."""
    res = sweep_speeds("heel-toe", SPEEDS, resolution=0, solver=starts_solver, progress=False,
                       chain_length=5, relax=False, seed_starts=seed_starts)
    calls = [line.split() for line in Path(f"{call_log}.starts").read_text().splitlines()]
    seeds = {(f"{v:.9f}", "cold", str(seed_starts)) for v in (0.3, 0.55, 0.8)}
    assert {tuple(c) for c in calls if c[2] != "1"} == (seeds if seed_starts > 1 else set())
    assert sorted(c[0] for c in calls if c[1] == "cold") == sorted(v for v, _, _ in seeds)
    assert len(calls) == len(SPEEDS)  # (every speed once: nothing is restarted here)
    assert set(_branches(res)) == ({0, 1} if seed_starts == 1 else {0})


def test_the_default_solver_solves_a_seed_from_the_built_in_starts_without_the_atlas(
        monkeypatch):
    """``solve_gait(starts=k)`` is ``optimize_gait(starts=k, atlas=False)``; a warm solve
    has one start."""
    import bipedopt.optimize.strategy as strategy
    from bipedopt.optimize.sweep import solve_gait

    seen = []
    monkeypatch.setattr(strategy, "optimize_gait", lambda v, gait, **kw: seen.append(kw))
    solve_gait(0.5, "heel-toe", starts=16, robot=None, knots=None)
    assert seen == [{"starts": 16, "atlas": False, "options": None, "robot": None,
                     "knots": None}]
    with pytest.raises(ParameterError, match=r"starts = 4 is invalid: it must be 1 with an "
                       r"initial_guess"):
        solve_gait(0.5, "heel-toe", starts=4, initial_guess=object())


def test_relaxation_pulls_a_costlier_chain_to_the_cheaper_branch(tmp_path, call_log):
    """Chains of 5 speeds seeded at 0.3 (branch 0), 0.55 and 0.8 m/s (branch 1): without
    relaxation 0.45-0.75 m/s stay on the costlier branch. Relaxed, every speed is on
    branch 0 and none can be improved from a neighbour; round 1 crosses the first chain
    boundary and walks on to 0.65 m/s (up to the next walk's first pair), round 2 the
    rest, round 3 finds nothing more."""
    kw = {"resolution": 0, "solver": branch_solver, "progress": False, "chain_length": 5}
    plain = sweep_speeds("heel-toe", SPEEDS, relax=False, **kw)
    assert set(_branches(plain)) == {0, 1} and _improvable(plain, branch_solver)
    assert plain.relaxation_rounds is None
    out = tmp_path / "sweep.csv"
    relaxed = sweep_speeds("heel-toe", SPEEDS, out=out, **kw)
    assert set(_branches(relaxed)) == {0}
    ok = relaxed.status == "optimal"
    np.testing.assert_allclose(relaxed.cost[ok], (relaxed.speeds[ok] - 0.4) ** 2 + 1.0)
    assert plain.feasible_intervals() == relaxed.feasible_intervals()
    assert _improvable(relaxed, branch_solver) == []  # neighbour-consistent
    assert relaxed.relaxation_rounds == 3 and relaxed.relaxed_to_fixed_point
    assert {p.relax_round for p in relaxed.points if p.origin is Origin.RELAX} == {1, 2}
    assert SweepResult.load(out).relaxation_rounds == 3
    # one record per speed in the result; re-running the same out solves nothing
    assert len(relaxed.speeds) == len(set(np.round(relaxed.speeds, 9)))
    n_calls = len(_calls(call_log))
    again = sweep_speeds("heel-toe", SPEEDS, out=out, **kw)
    assert len(_calls(call_log)) == n_calls
    assert again.points == relaxed.points and again.relaxation_rounds == 3


def test_relaxation_resumes_where_it_was_interrupted(tmp_path, monkeypatch):
    """Killed during the relaxation and re-run, the sweep ends on the same records, and
    the two runs solve each speed as often as one run (but for the interrupted solve)."""
    from collections import Counter

    def counts(log):
        return Counter(round(float(c.split()[0]), 6) for c in _calls(log))

    kw = {"resolution": 0, "solver": branch_solver, "progress": False, "chain_length": 5}
    ref_log, run_log = tmp_path / "ref.txt", tmp_path / "run.txt"
    monkeypatch.setenv(CALLS, str(ref_log))
    sweep_speeds("heel-toe", SPEEDS, relax=False, **kw)
    chain_calls = len(_calls(ref_log))
    ref_log.unlink()
    reference = sweep_speeds("heel-toe", SPEEDS, **kw)
    monkeypatch.setenv(CALLS, str(run_log))
    monkeypatch.setenv("BIPEDOPT_TEST_STOP_AFTER", str(chain_calls + 8))  # in round 1
    out = tmp_path / "sweep.csv"
    partial = sweep_speeds("heel-toe", SPEEDS, out=out, **kw)
    assert partial.relaxation_rounds is None
    assert any(p.origin is Origin.RELAX for p in SweepResult.load(out).points)
    monkeypatch.delenv("BIPEDOPT_TEST_STOP_AFTER")
    resumed = sweep_speeds("heel-toe", SPEEDS, out=out, **kw)
    assert _records(resumed) == _records(reference)
    assert resumed.relaxation_rounds == reference.relaxation_rounds
    extra = counts(run_log) - counts(ref_log)
    assert sum(extra.values()) == 1 and not (counts(ref_log) - counts(run_log))


def flip_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None, starts=1):
    """The stand-in, except that 0.45 m/s is optimal only warm from a slower gait: cold or
    from a faster one it is just infeasible (λ* 1.05)."""
    sol = fake_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess)
    if abs(v - 0.45) < 1e-9 and not (initial_guess is not None and initial_guess.speed < v):
        sol.status, sol.limit_scale, sol.violated = "infeasible", 1.05, ["torque"]
    return sol


def test_relaxation_makes_a_speed_optimal_from_its_optimal_neighbour():
    """One chain seeded at 0.55 m/s reaches 0.45 from above: infeasible, also after its
    cold restart, which splits the range in two. Relaxed, 0.45 is solved from 0.40 and
    is optimal; the range is one interval and only its outer ends are bisected."""
    kw = {"resolution": 0.01, "solver": flip_solver, "progress": False,
          "chain_length": len(SPEEDS)}
    plain = sweep_speeds("heel-toe", SPEEDS, relax=False, **kw)
    hole = next(p for p in plain.points if abs(p.speed - 0.45) < 1e-9)
    assert hole.status == "infeasible" and hole.restarts == 1
    assert len(plain.feasible_intervals()) == 2
    relaxed = sweep_speeds("heel-toe", SPEEDS, **kw)
    fixed = next(p for p in relaxed.points if abs(p.speed - 0.45) < 1e-9)
    assert fixed.status == "optimal" and fixed.origin is Origin.RELAX
    assert fixed.start == pytest.approx(0.4) and fixed.relax_round == 1
    (lo, hi), = relaxed.feasible_intervals()
    assert LOW <= lo <= LOW + 0.01 and HIGH - 0.01 <= hi <= HIGH
    bisected = [p.speed for p in relaxed.points if p.origin is Origin.BISECTION]
    assert bisected and all(v < 0.35 or v > 0.75 for v in bisected)
    assert _improvable(relaxed, flip_solver) == []  # (the bisected speeds too)
    # rounds 1-2 on the grid, round 3 beside the bisected speeds
    assert relaxed.relaxation_rounds == 3 and relaxed.relaxed_to_fixed_point


A_TOP = 0.7  # [m/s] the high end of branch A of the stand-in below


def bisection_branch_solver(v, gait, *, robot=None, knots=None, initial_guess=None,
                            options=None, starts=1):
    """Two branches: A (ds_duration 0.1) feasible up to A_TOP, just infeasible above it
    (λ* 1.05); B (0.2) the stand-in's range [LOW, HIGH] at 0.5 less cost. A warm solve
    stays on its guess's branch; a cold one lands on A, but for a cold cost-first solve
    above A_TOP -- a bisection's restart -- which lands on B."""
    sol = fake_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess)
    if initial_guess is not None:
        branch = round((initial_guess.ds_duration - 0.1) / 0.1)
    else:
        branch = int(v > A_TOP and not (options is not None and options.scale_first))
    sol.ds_duration = 0.1 + 0.1 * branch
    sol.cost -= 0.5 * branch
    if branch == 0 and A_TOP < v <= HIGH:
        sol.status, sol.limit_scale, sol.violated = "infeasible", 1.05, ["torque"]
        sol.margins = {"torque": (-0.05, "ss[0]")}
    return sol


def test_a_branch_found_by_bisection_is_relaxed_into_the_grid_and_moves_the_range_end():
    """The chain (seeded at 0.55 m/s on branch A) ends optimal at 0.70 and infeasible at
    0.75, also after the walk's cold λ*-first restart; the bisection's cold cost-first
    restart at 0.725 lands on the cheaper branch B. Relaxed with the bisected speeds among
    the grid, B spreads to every speed from there, 0.75 becomes optimal and the high end
    moves to B's (HIGH), bisected again; no solved speed can then be improved from a
    neighbour."""
    kw = {"resolution": 0.01, "solver": bisection_branch_solver, "progress": False,
          "chain_length": len(SPEEDS)}
    res = sweep_speeds("heel-toe", SPEEDS, **kw)
    first = next(p for p in res.points if abs(p.speed - 0.725) < 1e-9)
    assert first.origin is Origin.RESTART and first.start == pytest.approx(0.7)  # (bisecting)
    (lo, hi), = res.feasible_intervals()
    assert LOW <= lo <= LOW + 0.01 and HIGH - 0.01 <= hi <= HIGH
    assert set(_branches(res)) == {1}
    ok = res.status == "optimal"
    np.testing.assert_allclose(res.cost[ok], (res.speeds[ok] - 0.4) ** 2 + 0.5)
    assert _improvable(res, bisection_branch_solver) == []  # over every solved speed
    moved = next(p for p in res.points if abs(p.speed - 0.75) < 1e-9)
    assert moved.status == "optimal" and moved.origin is Origin.RELAX
    assert res.relaxed_to_fixed_point


def jump_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None, starts=1):
    """The two-branch stand-in (:func:`branch_solver`), but every cold solve lands on branch
    1, and a warm solve from a branch-1 gait more than 0.025 m/s away lands on branch 0:
    steps to next neighbours (0.01 m/s) keep branch 1; the default call's jump from an atlas
    entry escapes it."""
    sol = fake_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess)
    branch = 1
    if initial_guess is not None:
        branch = round((initial_guess.ds_duration - 0.1) / 0.1)
        branch = 0 if abs(initial_guess.speed - v) > 0.025 else branch
    sol.ds_duration = 0.1 + 0.1 * branch
    sol.cost += 0.5 * branch
    return sol


def _atlas_improvable(res, solver, grid=0.05) -> list[float]:
    """The speeds of ``res`` that a warm solve from the entries an atlas of ``res`` on
    ``grid`` gives the default call (:meth:`Atlas.neighbours`' rule, written out here)
    improves (:func:`_improves`)."""
    entries = [p for p in res.points if abs(p.speed / grid - round(p.speed / grid)) < 1e-6
               and p.status in ("optimal", "infeasible")]
    out = []
    for p in res.points:
        below = [e for e in entries if e.speed <= p.speed and p.speed - e.speed <= 0.1 + 1e-9]
        above = [e for e in entries if e.speed > p.speed and e.speed - p.speed <= 0.1 + 1e-9]
        out += [p.speed for e in below[-1:] + above[:1] if _improves(solver, p, e)]
    return out


def test_the_relaxation_solves_each_speed_from_its_anchors_as_the_default_call_does():
    """Speeds every 0.01 m/s; steps of 0.01 stay on the costlier branch 1 where the chain's
    seed landed, a jump of more than 0.025 lands on branch 0. With next neighbours only,
    the fixed point is branch 1 everywhere, and a solve from the atlas entries at the
    multiples of 0.05 m/s (the default call's starts) is cheaper at most speeds. With the
    anchors (the default), the jumps from 0.45 and 0.50 bring branch 0, which spreads to
    every speed: no speed is improved from its neighbours nor from its atlas entries."""
    speeds = np.round(np.arange(0.40, 0.6001, 0.01), 6)
    kw = {"resolution": 0, "solver": jump_solver, "progress": False,
          "chain_length": len(speeds)}
    plain = sweep_speeds("heel-toe", speeds, anchors=None, **kw)
    assert set(_branches(plain)) == {1} and plain.relaxed_to_fixed_point
    assert len(_atlas_improvable(plain, jump_solver)) >= 10
    anchored = sweep_speeds("heel-toe", speeds, **kw)
    assert set(_branches(anchored)) == {0} and anchored.relaxed_to_fixed_point
    np.testing.assert_allclose(anchored.cost, (anchored.speeds - 0.4) ** 2 + 1.0)
    assert _improvable(anchored, jump_solver) == []
    assert _atlas_improvable(anchored, jump_solver) == []
    jumps = [p for p in anchored.points if p.origin is Origin.RELAX and p.start is not None
             and abs(p.start - p.speed) > 0.015]
    assert jumps and all(abs(p.start / 0.05 - round(p.start / 0.05)) < 1e-6 for p in jumps)


@pytest.mark.parametrize("anchors", [0, -0.05, float("nan"), "0.05", True])
def test_bad_anchors_are_a_clear_error(anchors):
    with pytest.raises(ParameterError, match="anchors"):
        sweep_speeds("heel-toe", [0.4, 0.5], anchors=anchors, solver=fake_solver,
                     progress=False)


def drifting_solver(v, gait, *, robot=None, knots=None, initial_guess=None, options=None, starts=1):
    """The stand-in, except that a warm solve always costs 0.01 less than its start."""
    sol = fake_solver(v, gait, robot=robot, knots=knots, initial_guess=initial_guess)
    if initial_guess is not None:
        sol.cost = initial_guess.cost - 0.01
    return sol


def test_relaxation_stops_at_its_round_limit_and_says_so():
    """A record is replaced only by a better one, so the relaxation cannot cycle; it ends
    unless some warm solve keeps finding cheaper gaits forever, as this stand-in does.
    The rounds stop at MAX_ROUNDS (10) with a warning, and the result says so."""
    from bipedopt.optimize.sweep.relax import MAX_ROUNDS

    speeds = [0.4, 0.45, 0.5, 0.55, 0.6]
    with pytest.warns(RuntimeWarning, match=r"stopped after 10 rounds.*\(no fixed point\)"):
        res = sweep_speeds("heel-toe", speeds, resolution=0, solver=drifting_solver,
                           progress=False, chain_length=5)
    assert MAX_ROUNDS == 10 and res.relaxation_rounds == 10
    assert res.relaxed_to_fixed_point is False
    assert max(p.relax_round for p in res.points) == 10


def test_relaxation_walks_on_from_a_restart_that_found_a_cheaper_branch(tmp_path, call_log,
                                                                       monkeypatch):
    """One chain, seeded cold at 0.55 m/s on the costlier branch 1; the walk down fails
    warm at 0.35 and the cold restart there lands on branch 0. Without a chain boundary,
    only the relaxation from that restart brings 0.40-0.75 m/s to branch 0."""
    monkeypatch.setenv("BIPEDOPT_TEST_FLAKY", "0.33 0.37")  # warm solves fail at 0.35
    kw = {"resolution": 0, "solver": branch_solver, "progress": False,
          "chain_length": len(SPEEDS)}
    plain = sweep_speeds("heel-toe", SPEEDS, relax=False, **kw)
    restart = next(p for p in plain.points if abs(p.speed - 0.35) < 1e-9)
    assert restart.origin is Origin.RESTART and restart.status == "optimal"
    assert set(_branches(plain)) == {0, 1}
    out = tmp_path / "sweep.csv"
    relaxed = sweep_speeds("heel-toe", SPEEDS, out=out, **kw)
    assert set(_branches(relaxed)) == {0}
    ok = relaxed.status == "optimal"
    np.testing.assert_allclose(relaxed.cost[ok], (relaxed.speeds[ok] - 0.4) ** 2 + 1.0)
    assert {p.origin for p in relaxed.points if p.speed > 0.37 and p.status == "optimal"} \
        == {Origin.RELAX}
    n_calls = len(_calls(call_log))
    again = sweep_speeds("heel-toe", SPEEDS, out=out, **kw)
    assert len(_calls(call_log)) == n_calls
    np.testing.assert_array_equal(again.cost, relaxed.cost)


@pytest.mark.slow
def test_relaxation_gives_the_same_result_with_a_process_pool():
    kw = {"resolution": 0.01, "solver": branch_solver, "progress": False, "chain_length": 5}
    here = sweep_speeds("heel-toe", SPEEDS, **kw)
    with ProcessPoolExecutor(max_workers=2) as pool:
        there = sweep_speeds("heel-toe", SPEEDS, executor=pool, **kw)
    assert _records(here) == _records(there)
    assert here.relaxation_rounds == there.relaxation_rounds == 4  # (4: beside the bisected)


def test_the_default_solver_lifts_the_dynamics_of_warm_starts_only(monkeypatch):
    """Cold solves keep the default transcription; warm ones (every kind: walk steps,
    restarts' retries with their own options) get ``lift_dynamics`` and keep the rest."""
    from bipedopt.optimize import solve
    from bipedopt.optimize.solve import SolveOptions
    from bipedopt.optimize.sweep import _default_solver

    calls = []
    monkeypatch.setattr(solve, "solve_from", lambda v, gait, **kw: calls.append(kw))
    run = _default_solver()
    run(0.5, "heel-toe", knots=None, initial_guess=None)
    run(0.5, "heel-toe", initial_guess=None, options=SolveOptions(scale_first=True))
    run(0.5, "heel-toe", initial_guess="neighbour")
    run(0.5, "heel-toe", initial_guess="neighbour", options=SolveOptions(scale_first=True))
    assert "options" not in calls[0] and calls[0]["knots"] is None
    assert not calls[1]["options"].problem.lift_dynamics and calls[1]["options"].scale_first
    assert calls[2]["options"].problem.lift_dynamics
    assert calls[3]["options"].problem.lift_dynamics and calls[3]["options"].scale_first
    assert calls[3]["options"].problem == replace(SolveOptions().problem, lift_dynamics=True)




def test_the_progress_line_counts_the_listed_speeds_and_the_bisection_apart(capsys):
    """15 listed speeds; bisecting both range ends of [LOW, HIGH] to 0.005 from 0.05
    intervals adds 4 speeds per end (0.05 / 2^4 < 0.005): the last line counts 15/15
    listed speeds and the 8 bisection speeds apart (never more done than listed)."""
    res = sweep_speeds("heel-toe", SPEEDS, resolution=0.005, solver=fake_solver,
                       progress=True, chain_length=6, relax=False)
    extra = len(res.points) - len(SPEEDS)
    assert extra == 8
    last = capsys.readouterr().err.strip().split("\r")[-1]
    assert last.startswith(f"heel-toe: {len(SPEEDS)}/{len(SPEEDS)} speeds (+{extra} bisection)")
