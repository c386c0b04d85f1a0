"""The gait atlas: its entries, neighbours, files and robot identity."""

import dataclasses

import numpy as np
import pytest
from solutions import guess_solution

from bipedopt.exceptions import ParameterError
from bipedopt.optimize.atlas import Atlas, robot_key
from bipedopt.solution import load_solution


def _entries(speeds=(0.5, 0.6, 0.7), gait="heel-toe"):
    base = guess_solution(gait, 0.9)
    return [dataclasses.replace(base, speed=v, status="optimal", cost=100 + v) for v in speeds]


def test_neighbours_are_the_nearest_entries_on_either_side_within_reach(hydroid):
    atlas = Atlas.from_solutions(_entries())
    assert [s.speed for s in atlas.neighbours("heel-toe", 0.64, hydroid)] == [0.6, 0.7]
    assert [s.speed for s in atlas.neighbours("heel-toe", 0.6, hydroid)] == [0.6, 0.7]
    assert [s.speed for s in atlas.neighbours("heel-toe", 0.75, hydroid)] == [0.7]
    assert atlas.neighbours("heel-toe", 0.95, hydroid) == []  # beyond REACH
    assert atlas.neighbours("flat-foot", 0.6, hydroid) == []  # no entry of that gait
    assert atlas.neighbours("heel-toe", 0.6, hydroid, knots=(5, 3)) == []  # other knots
    assert atlas.neighbours("heel-toe", 0.6, hydroid, distribution="paper") == []


def test_another_robot_gets_no_neighbours(hydroid):
    from bipedopt.robot.biped import Biped
    from bipedopt.robot.hydroid import HydroidParameters, JointLimits

    atlas = Atlas.from_solutions(_entries())
    assert robot_key(hydroid) == atlas.robot
    stronger = Biped.hydroid(HydroidParameters(knee=JointLimits(12.0, 10.0, 100.0)))
    assert robot_key(stronger) != atlas.robot  # the limits are part of the identity
    assert atlas.neighbours("heel-toe", 0.6, stronger) == []


def test_a_robot_with_its_masses_scaled_after_loading_is_another_robot(hydroid):
    """The model's inertias are part of the identity, not only the URDF it was loaded from.

    ``scaled_robot`` keeps the URDF text and changes the Pinocchio model (masses and
    rotational inertias x1.1): no atlas entry of the Hydroid starts its solves. Scaled by
    1 it is the Hydroid again (same key: the inertias, not the instance, decide).
    """
    from bipedopt.simulate.disturbances import scaled_robot

    atlas = Atlas.from_solutions(_entries())
    heavier = scaled_robot(hydroid, 1.1)
    assert heavier.urdf == hydroid.urdf
    assert robot_key(heavier) != atlas.robot
    assert atlas.neighbours("heel-toe", 0.6, heavier) == []
    assert robot_key(scaled_robot(hydroid, 1.0)) == atlas.robot


def test_a_solution_of_the_heavier_robot_reloads_the_heavier_robot(hydroid, tmp_path):
    """Saved and loaded, a solution of ``scaled_robot(hydroid, 1.1)`` is of a robot 1.1
    times as heavy (to 1e-12), with every body's inertia scaled and its centre of mass
    kept, and the same atlas key; the copy's limits are not the original's arrays."""
    from bipedopt.simulate.disturbances import scaled_robot

    heavier = scaled_robot(hydroid, 1.1)
    assert heavier.torque_limit is not hydroid.torque_limit
    np.testing.assert_array_equal(heavier.torque_limit, hydroid.torque_limit)
    sol = dataclasses.replace(guess_solution(), robot=heavier)
    back = load_solution(sol.save(tmp_path / "heavier.npz")).robot
    assert abs(back.total_mass / hydroid.total_mass - 1.1) < 1e-12
    for a, b in zip(back.model.inertias, hydroid.model.inertias, strict=True):
        np.testing.assert_allclose(a.inertia, 1.1 * b.inertia, rtol=1e-12, atol=0)
        np.testing.assert_allclose(a.lever, b.lever, rtol=0, atol=1e-15)
    assert robot_key(back) == robot_key(heavier) != robot_key(hydroid)
    nominal = load_solution(guess_solution().save(tmp_path / "nominal.npz")).robot
    assert robot_key(nominal) == robot_key(hydroid)


def test_failed_solutions_are_left_out_and_an_empty_atlas_is_an_error():
    entries = _entries()
    failed = dataclasses.replace(entries[0], speed=0.55, status="failed")
    atlas = Atlas.from_solutions([*entries, failed])
    assert [s.speed for s in atlas.entries["heel-toe"]] == [0.5, 0.6, 0.7]
    with pytest.raises(ParameterError, match="at least one optimal or infeasible"):
        Atlas.from_solutions([failed])


@pytest.mark.slow
def test_save_load_round_trip_keeps_each_entry(tmp_path, hydroid):
    atlas = Atlas.from_solutions(_entries() + _entries((0.4,), "flat-foot"))
    back = Atlas.load(atlas.save(tmp_path / "atlas"))
    assert back.robot == atlas.robot
    # loading reads the index; a call loads only the entries it starts from
    assert [s.speed for s in back.neighbours("heel-toe", 0.64, hydroid)] == [0.6, 0.7]
    assert sorted(back.entries["heel-toe"].loaded) == [1, 2]
    for gait, sols in atlas.entries.items():
        assert [s.speed for s in back.entries[gait]] == [s.speed for s in sols]
        for a, b in zip(sols, back.entries[gait], strict=True):
            np.testing.assert_array_equal(a.x, b.x)
            assert a.cost == b.cost and a.knots == b.knots
    with pytest.raises(ParameterError, match="atlas.json"):
        Atlas.load(tmp_path / "nowhere")


def test_an_atlas_from_a_sweep_store_keeps_the_best_record_per_speed(tmp_path):
    store = tmp_path / "sweep.csv"
    folder = tmp_path / "sweep.csv.solutions"
    folder.mkdir()
    worse, better = _entries((0.6,)) * 2
    worse = dataclasses.replace(worse, cost=500.0)
    worse.save(folder / "heel-toe_0.600000.npz")
    better.save(folder / "heel-toe_0.600000polish.npz")
    atlas = Atlas.from_store(store)
    assert [s.cost for s in atlas.entries["heel-toe"]] == [better.cost]


def test_an_unreadable_shipped_atlas_is_a_warning_and_no_atlas(tmp_path, monkeypatch):
    from bipedopt.optimize import atlas as module

    (tmp_path / "atlas.json").write_text('{"robot": "x", "entries": {"heel-toe": ["a.npz"]}}')
    monkeypatch.setattr(module, "BUILTIN", tmp_path)
    monkeypatch.setattr(module, "_BUILTIN", {})
    with pytest.warns(RuntimeWarning, match="cannot be read"):
        assert Atlas.builtin() is None


@pytest.mark.slow
def test_the_default_call_at_an_atlas_speed_gives_the_sweeps_answer():
    """Heel-toe 0.83 m/s: the docs sweep reached its gait there from 0.82 m/s, whose branch
    came by a jump from 0.85; a solve from the gaits at 0.80 or 0.85 m/s lands about 3 %
    costlier. The shipped atlas holds every speed of the docs sweep, and the entry at the
    speed is the call's only start: the default call gives the docs sweep's record
    (status, cost within its 0.1 % relaxation tolerance)."""
    from pathlib import Path

    from bipedopt import optimize_gait
    from bipedopt.optimize.sweep import SweepResult

    sweep = SweepResult.load(Path(__file__).parents[1] / "docs/data/sweep_0.01.csv", "heel-toe")
    record = next(p for p in sweep.points if abs(p.speed - 0.83) < 1e-9)
    assert record.start == pytest.approx(0.82)
    sol = optimize_gait(0.83, "heel-toe")
    assert sol.status == record.status == "optimal"
    assert sol.stats["starts"]["count"] == 1
    assert sol.stats["starts"]["best"] == "atlas 0.830 m/s"
    assert sol.cost == pytest.approx(record.cost, rel=1e-3)
