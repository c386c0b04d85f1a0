"""docs/make_push_study.py finds the largest recovered push and keeps finished runs.

The search is checked against an oracle with a known threshold (recovered below it), and
the run store against a CSV written beforehand: a rerun reads it and simulates nothing.
"""

import importlib.util
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "docs" / "make_push_study.py"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("make_push_study", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Oracle:
    """Recovers every push of magnitude below ``threshold`` (none at all if it is 0)."""

    def __init__(self, threshold: float):
        self.threshold, self.asked = threshold, []

    def recovered(self, sol, impulse, steps):
        self.asked.append(impulse)
        return abs(impulse) < self.threshold


@pytest.mark.parametrize("threshold", [0.3, 1.0, 5.7, 23.2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_search_brackets_the_threshold_to_the_resolution(study, threshold, sign):
    oracle = Oracle(threshold)
    found = study.largest_recovered(oracle, None, sign, 8, 0.25)
    assert found < threshold <= found + 0.25
    assert all(a * sign >= 0 for a in oracle.asked)  # one direction only


def test_a_gait_that_falls_unpushed_recovers_no_push(study):
    oracle = Oracle(0.0)
    assert math.isnan(study.largest_recovered(oracle, None, 1.0, 8, 0.25))
    assert oracle.asked == [0.0]


def test_a_push_beyond_the_largest_tried_is_reported_as_the_largest(study):
    assert study.largest_recovered(Oracle(1e9), None, 1.0, 8, 0.25) == study.LARGEST


def test_finished_runs_are_read_back_and_not_simulated_again(study, tmp_path, monkeypatch):
    path = tmp_path / "push_runs.csv"
    path.write_text("gait,speed,impulse,time,recovered,steps,fell_reason\n"
                    "heel-toe,0.500,2.0000,1.8000,True,8,\n"
                    "heel-toe,0.500,-4.0000,1.8000,False,3,tracking error above 0.5 rad\n")

    def no_simulation(*args, **kwargs):
        raise AssertionError("a finished run was simulated again")

    monkeypatch.setattr(study, "simulate", no_simulation)
    runs = study.Runs(path)
    sol = SimpleNamespace(gait="heel-toe", speed=0.5)
    assert runs.recovered(sol, 2.0, 8) is True
    assert runs.recovered(sol, -4.0, 8) is False
