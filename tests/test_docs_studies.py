"""docs/make_walk_map.py and docs/make_margin_study.py keep finished rows and walk what they say.

A rerun over a CSV that holds every row simulates and solves nothing and leaves the file
as it was; a missing row is computed from the atlas entry it names (checked against a
simulation of that entry made here, one step), and appended.
"""

import csv
import importlib.util
import sys
from pathlib import Path

import pytest

import bipedopt
from bipedopt.simulate import simulate

DOCS = Path(__file__).resolve().parent.parent / "docs"


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, DOCS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _forbidden(*args, **kwargs):
    raise AssertionError("a finished row was computed again")


def _rerun_computes_nothing(study, script: str, path: Path, rows: list[dict], compute: str,
                            monkeypatch) -> None:
    """``study.main()`` over a CSV of ``rows`` that holds every row: ``compute`` is not
    called and the file is left as it was."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=study.FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    before = path.read_text()
    monkeypatch.setattr(study, compute, _forbidden)
    monkeypatch.setattr(sys, "argv", [script, "--out", str(path.parent)])
    study.main()
    assert path.read_text() == before


def test_walk_map_reads_finished_rows_back(tmp_path, monkeypatch):
    study = _module("make_walk_map")
    atlas = bipedopt.optimize.atlas.Atlas.builtin()
    rows = [{"gait": g, "speed": f"{e.header(i).speed:.3f}", "steps": 20, "fell": "",
             "error": "0.0010", "slips": 0, "impacts": 40}
            for g, e in atlas.entries.items() for i in range(len(e))
            if e.header(i).status == "optimal"
            and bipedopt.optimize.atlas.on_grid(e.header(i).speed, 0.05)]
    _rerun_computes_nothing(study, "make_walk_map.py", tmp_path / "walk_map.csv", rows,
                            "walk", monkeypatch)


def test_walk_map_row_is_the_simulation_of_the_atlas_entry():
    study = _module("make_walk_map")
    row = study.walk("flat-foot", 0.5, steps=1)
    sim = simulate(bipedopt.load_solution(study.ATLAS / "flat-foot" / "v0.500.npz"), steps=1)
    assert row["steps"] == sim.steps_completed == 1 and row["fell"] == ""
    assert row["impacts"] == len(sim.events_of("impact"))


def test_margin_study_reads_finished_rows_back(tmp_path, monkeypatch):
    study = _module("make_margin_study")
    rows = [{"gait": gait, "speed": f"{v:.3f}", "margin": margin, "status": "infeasible",
             "cost": "1.0", "limit_scale": "1.1"}
            for gait, speeds in study.SPEEDS.items() for v in speeds for margin in ("1", "0.9")]
    _rerun_computes_nothing(study, "make_margin_study.py", tmp_path / "margin_study.csv",
                            rows, "row_of", monkeypatch)


def test_a_margin_of_one_is_the_atlas_plan_and_a_margin_scales_the_torques_only():
    study = _module("make_margin_study")
    hydroid = bipedopt.Biped.hydroid()
    entry = study.margin_plan("heel-toe", 0.5, 1.0, hydroid)
    assert entry.cost == bipedopt.load_solution(study.ATLAS / "heel-toe" / "v0.500.npz").cost
    low = study.margin_robot(hydroid, 0.9)
    assert low.torque_limit == pytest.approx([27, 9, 18, 27, 9, 18], rel=1e-12)  # (Table IV x 0.9)
    assert low.torque_limit == pytest.approx(0.9 * hydroid.torque_limit, rel=1e-12)
    assert low.velocity_limit == pytest.approx(hydroid.velocity_limit, rel=1e-12)
    assert low.power_limit == pytest.approx(hydroid.power_limit, rel=1e-12)
