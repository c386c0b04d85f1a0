"""Every example runs in its --quick mode (seconds; no optimizer run)."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_every_example_is_listed_in_the_examples_readme():
    listed = (EXAMPLES / "README.md").read_text()
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == ["01_optimize.py", "02_sweep.py", "03_playback.py", "04_figures.py",
                       "05_talos.py"]
    for name in scripts:
        assert f"`{name}`" in listed


@pytest.mark.parametrize(("script", "expected"), [
    pytest.param("01_optimize.py", ["heel_toe_0.9.npz"], marks=pytest.mark.slow),
    pytest.param("02_sweep.py", [], marks=pytest.mark.slow),
    pytest.param("03_playback.py", ["walk.html"], marks=pytest.mark.slow),
    pytest.param("04_figures.py", [f"figures/{n}.png" for n in ("stick", "feet", "torques",
                                                                "reactions")],
                 marks=pytest.mark.slow),
    pytest.param("05_talos.py", ["talos.html"], marks=pytest.mark.slow),
])
def test_example_runs_in_quick_mode(script, expected, tmp_path):
    result = subprocess.run([sys.executable, str(EXAMPLES / script), "--quick"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    for name in expected:
        assert (tmp_path / name).is_file(), name
    if script == "02_sweep.py":
        rows = [ln for ln in result.stdout.splitlines() if ln.strip()[:4] in ("0.80", "0.90",
                                                                              "1.00")]
        assert len(rows) == 3, result.stdout
    if script == "03_playback.py":
        assert "meshcat viewer: http://127.0.0.1:" in result.stdout
