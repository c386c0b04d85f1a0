import subprocess
import sys

import pytest

from bipedopt.cli import main


def test_info_prints_the_hydroid_summary(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "total mass 44.8" in out
    assert "left_knee" in out and "friction mu = 0.7" in out


def test_unknown_subcommand_exits_2_with_a_message(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["optimise"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'optimise'" in capsys.readouterr().err


def test_missing_subcommand_exits_2(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([])
    assert exit_info.value.code == 2
    assert "required: COMMAND" in capsys.readouterr().err


def test_python_dash_m_bipedopt_info():
    result = subprocess.run([sys.executable, "-m", "bipedopt", "info"],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    assert "44.8" in result.stdout


def test_compile_says_why_it_cannot(capsys, monkeypatch):
    monkeypatch.setenv("BIPEDOPT_COMPILE", "0")
    assert main(["compile"]) == 1
    assert "BIPEDOPT_COMPILE=0" in capsys.readouterr().err
    monkeypatch.setenv("BIPEDOPT_COMPILE", "1")
    monkeypatch.setenv("CC", "no-such-compiler-bipedopt")
    assert main(["compile"]) == 1
    assert "no C compiler" in capsys.readouterr().err
    monkeypatch.setenv("CC", "cc")
    assert main(["compile", "--gait", "gait3"]) == 1
    assert "gait3" in capsys.readouterr().err
