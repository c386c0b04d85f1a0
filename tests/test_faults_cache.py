"""Faults of the compiled-kernel cache: it accelerates, it never decides.

A tiny kernel (3 variables, 2 rows and a cost term) is compiled once; each case damages
a copy of that cache and checks that loading falls back to CasADi's virtual machine
(None) with one warning naming the cache folder -- no crash, no raw error -- and that
the damaged record is gone, so that the kernel is compiled again. The ``slow`` case
solves a gait with every kernel of its NLP damaged and compares with
``BIPEDOPT_COMPILE=0``, to the bit.
"""

import logging
import os
import shutil
import subprocess
import sys
from collections import OrderedDict

import casadi as ca
import numpy as np
import pytest
from faults import flip_byte, listing, truncate, unwritable

from bipedopt.optimize import compiled, kernels

pytestmark = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler (cc)")


def _signature() -> str:
    x, v = ca.SX.sym("x", 3), ca.SX.sym("v")
    out = ca.vertcat(x[0] * x[1] + v, ca.sin(x[2]), x[0] ** 2 + x[2] * v)
    return "2 cost " + ca.Function("kernel", [x, v], [out]).serialize()


SIGNATURE = _signature()
NAME = compiled.kernel_name(SIGNATURE)
SHAPE = (3, 2, True)  # (variables, rows, cost term)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A cache holding the tiny kernel, compiled."""
    root = tmp_path_factory.mktemp("built")
    with pytest.MonkeyPatch.context() as m:
        m.setenv("BIPEDOPT_CACHE", str(root))
        m.setenv("BIPEDOPT_COMPILE", "1")
        assert compiled.compile_kernels([(NAME, SIGNATURE)], wait=True) == [NAME]
    assert (root / "kernels" / f"{NAME}.done").exists()
    return root


@pytest.fixture
def cache(built, tmp_path, monkeypatch):
    """A fresh copy of the built cache, in use; nothing loaded or warned in this process."""
    shutil.copytree(built, tmp_path / "cache")
    monkeypatch.setenv("BIPEDOPT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("BIPEDOPT_COMPILE", "1")
    monkeypatch.setattr(compiled, "_LOADED", {})
    monkeypatch.setattr(compiled, "_WARNED", set())
    return tmp_path / "cache" / "kernels"


def _vm_values():
    fns = compiled.differentiate(SIGNATURE)
    args = {"hess": ([1.0, 2.0, 3.0], 0.5, [1.0, -1.0, 2.0]), "jac": ([1.0, 2.0, 3.0], 0.5),
            "grad": ([1.0, 2.0, 3.0], 0.5)}
    return fns, args


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records
            if r.name == "bipedopt" and r.levelno == logging.WARNING]


def _falls_back(cache, caplog, problem: str) -> None:
    """Loading gives the virtual machine, one warning names the folder and the problem."""
    with caplog.at_level(logging.INFO, logger="bipedopt"):
        assert compiled.load(NAME, SHAPE) is None
    warned = _warnings(caplog)
    assert len(warned) == 1, warned
    assert warned[0].startswith(f"kernel cache {cache}: ") and problem in warned[0], warned[0]
    assert "CasADi's virtual machine" in warned[0]


def test_an_intact_cache_loads_the_kernel_with_the_virtual_machines_values(cache, caplog):
    fns = compiled.load(NAME, SHAPE)
    assert fns is not None and not _warnings(caplog)
    vm, args = _vm_values()
    for attr, fn in fns.items():
        for a, b in zip(fn(*args[attr]) if attr != "hess" else [fn(*args[attr])],
                        vm[attr](*args[attr]) if attr != "hess" else [vm[attr](*args[attr])],
                        strict=True):
            np.testing.assert_array_equal(np.array(ca.densify(a)), np.array(ca.densify(b)))
    record = (cache / f"{NAME}.done").read_text().split()
    assert record[:2] == ["hess", "so"] and int(record[2]) == \
        (cache / f"{NAME}_hess.so").stat().st_size and len(record[3]) == 64


@pytest.mark.parametrize(("damage", "problem"), [
    (lambda c: truncate(c / f"{NAME}_hess.so", 4000), f"{NAME}_hess.so does not match its record"),
    (lambda c: (c / f"{NAME}_jac.so").write_bytes(os.urandom((c / f"{NAME}_jac.so").stat()
                                                             .st_size)),
     f"{NAME}_jac.so does not match its record"),
    (lambda c: flip_byte(c / f"{NAME}_grad.so", 0.4), f"{NAME}_grad.so does not match"),
    (lambda c: (c / f"{NAME}_grad.so").unlink(), f"{NAME}_grad.so is missing"),
    (lambda c: (c / f"{NAME}.done").write_text("hess so\njac\n"), f"{NAME}.done is garbled"),
    (lambda c: (c / f"{NAME}.done").write_text("hess none\n"), f"{NAME}.done lacks"),
], ids=["truncated library", "library of random bytes", "one byte flipped", "library missing",
        "garbled record", "record without every Function"])
def test_a_damaged_kernel_falls_back_and_is_compiled_again(cache, caplog, damage, problem):
    damage(cache)
    _falls_back(cache, caplog, problem)
    assert not (cache / f"{NAME}.done").exists()  # (compile_kernels takes it up again)


def test_a_truncated_library_does_not_kill_the_process(cache):
    """Loaded with dlopen, a truncated library is a SIGBUS: it must never be loaded."""
    truncate(cache / f"{NAME}_hess.so", (cache / f"{NAME}_hess.so").stat().st_size // 2)
    code = (f"from bipedopt.optimize import compiled; "
            f"print(compiled.load({NAME!r}, {SHAPE!r}))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env={**os.environ})
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "None"
    assert f"kernel cache {cache}: {NAME}_hess.so does not match its record" in run.stderr


@pytest.mark.parametrize("damage", [
    lambda c: (c / f"{NAME}.done").write_bytes(b"\xff\xfe" + os.urandom(60)),
    lambda c: ((c / f"{NAME}.done").unlink(), (c / f"{NAME}.done").mkdir()),
], ids=["binary record", "record is a folder"])
def test_an_unreadable_record_falls_back(cache, caplog, damage):
    damage(cache)
    _falls_back(cache, caplog, f"cannot read {NAME}.done")


@pytest.mark.parametrize("shape", [(4, 2, True), (3, 1, True), (3, 2, False)])
def test_another_kernels_libraries_are_not_used(cache, caplog, shape):
    """Intact libraries that match their record, asked for by a kernel of another shape
    (variables, rows, cost term): a copied or planted cache."""
    with caplog.at_level(logging.INFO, logger="bipedopt"):
        assert compiled.load(NAME, shape) is None
    warned = _warnings(caplog)
    assert len(warned) == 1 and f"the libraries of {NAME} are not its kernel's" in warned[0]
    assert not (cache / f"{NAME}.done").exists()  # (compiled again for this kernel)


def test_one_warning_per_cache_folder(cache, caplog):
    truncate(cache / f"{NAME}_hess.so", 100)
    _falls_back(cache, caplog, "does not match")
    with caplog.at_level(logging.INFO, logger="bipedopt"):
        (cache / f"{NAME}.done").write_text("garbled\n")
        assert compiled.load(NAME, SHAPE) is None
    assert len(_warnings(caplog)) == 1
    assert any("garbled" in r.getMessage() and r.levelno == logging.INFO
               for r in caplog.records)


@pytest.mark.parametrize(("block", "problem"), [
    (lambda root: root.write_text("not a folder"), "cannot compile kernels there (Not a "
                                                   "directory: "),
    (lambda root: (root.mkdir(), (root / "kernels").write_text("")),
     "cannot compile kernels there (File exists: "),
], ids=["cache is a file", "kernels is a file"])
def test_a_file_where_the_cache_folder_should_be(tmp_path, monkeypatch, caplog, block, problem):
    root = tmp_path / "cache"
    block(root)
    before = listing(tmp_path)
    monkeypatch.setenv("BIPEDOPT_CACHE", str(root))
    monkeypatch.setenv("BIPEDOPT_COMPILE", "1")
    monkeypatch.setattr(compiled, "_WARNED", set())
    with caplog.at_level(logging.INFO, logger="bipedopt"):
        assert compiled.compile_kernels([(NAME, SIGNATURE)]) == []
        assert compiled.load(NAME, SHAPE) is None
    warned = _warnings(caplog)
    assert len(warned) == 1 and problem in warned[0] and str(root / "kernels") in warned[0]
    assert listing(tmp_path) == before


def test_a_read_only_cache_compiles_nothing_and_leaves_nothing(cache, monkeypatch, caplog):
    (cache / f"{NAME}.done").unlink()
    before = listing(cache)
    unwritable(monkeypatch, cache)
    with caplog.at_level(logging.INFO, logger="bipedopt"):
        assert compiled.compile_kernels([(NAME, SIGNATURE)]) == []
    warned = _warnings(caplog)
    assert len(warned) == 1 and "cannot compile kernels there (Permission denied: " in warned[0]
    assert listing(cache) == before  # (no lock, no signature left behind)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders: the "
                                              "simulated case above covers it")
def test_a_chmod_read_only_cache_compiles_nothing(cache, caplog):
    (cache / f"{NAME}.done").unlink()
    cache.chmod(0o555)
    try:
        with caplog.at_level(logging.INFO, logger="bipedopt"):
            assert compiled.compile_kernels([(NAME, SIGNATURE)]) == []
            assert compiled.load(NAME, SHAPE) is None
    finally:
        cache.chmod(0o755)
    assert len(_warnings(caplog)) == 1


@pytest.mark.slow
def test_concurrent_compilers_of_one_kernel_leave_a_consistent_cache(cache, caplog):
    """Three compilers at once (as when a stale lock is retaken): each builds in its own
    folder, so the record always matches the libraries in place."""
    for path in cache.iterdir():
        path.unlink()
    (cache / f"{NAME}.kernel").write_text(SIGNATURE)
    code = f"from bipedopt.optimize.compiled import _compile; _compile({NAME!r})"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(3)]
    assert [p.wait(timeout=300) for p in procs] == [0, 0, 0]
    assert sorted(listing(cache)) == sorted(f"{NAME}{s}" for s in
                                            (".done", "_hess.so", "_jac.so", "_grad.so"))
    assert compiled.load(NAME, SHAPE) is not None and not _warnings(caplog)


@pytest.mark.slow
def test_precompile_into_a_read_only_cache_returns_at_once(cache, hydroid, monkeypatch,
                                                           caplog):
    """No kernel can be compiled there: precompile waits for none of them."""
    import time

    from bipedopt.optimize.kernels import precompile
    from bipedopt.optimize.problem import build_problem

    problem = build_problem("heel-toe", robot=hydroid)
    monkeypatch.setattr(kernels, "_KERNELS", OrderedDict())
    before = listing(cache)
    unwritable(monkeypatch, cache)
    t0 = time.monotonic()
    with caplog.at_level(logging.INFO, logger="bipedopt"):
        counts = precompile([problem], timeout=600)
    assert time.monotonic() - t0 < 60
    assert counts == {"kernels": 7, "compiled": 0, "missing": 7}
    assert len(_warnings(caplog)) == 1 and listing(cache) == before


@pytest.mark.slow
def test_a_solve_with_a_damaged_cache_gives_the_virtual_machines_result(built, tmp_path,
                                                                        monkeypatch, caplog):
    """Every kernel of the NLP has a record: half with truncated libraries, half with
    another kernel's. The solve warns once and ends where BIPEDOPT_COMPILE=0 ends."""
    from bipedopt import optimize_gait
    from bipedopt.optimize import cache as problems
    from bipedopt.optimize.cache import cached_problem

    def solve():
        monkeypatch.setattr(kernels, "_KERNELS", OrderedDict())
        monkeypatch.setattr(problems, "_CACHE", OrderedDict())
        return optimize_gait(0.5, "heel-toe")

    monkeypatch.setenv("BIPEDOPT_COMPILE", "0")
    reference = solve()
    folder = tmp_path / "kernels"
    shutil.copytree(built / "kernels", folder)
    monkeypatch.setenv("BIPEDOPT_CACHE", str(tmp_path))
    monkeypatch.setenv("BIPEDOPT_COMPILE", "1")
    monkeypatch.setenv("CC", "no-such-compiler-bipedopt")  # (nothing compiled meanwhile)
    monkeypatch.setattr(compiled, "_LOADED", {})
    monkeypatch.setattr(compiled, "_WARNED", set())
    names = [k.name for k, _ in kernels._members(cached_problem(None, "heel-toe", None))
             .values()]
    for i, name in enumerate(names):
        shutil.copy(folder / f"{NAME}.done", folder / f"{name}.done")
        for attr in compiled.ATTRIBUTES:
            lib = folder / f"{name}_{attr}.so"
            shutil.copy(folder / f"{NAME}_{attr}.so", lib)
            if i % 2 == 0:
                truncate(lib, lib.stat().st_size // 2)
    with caplog.at_level(logging.INFO, logger="bipedopt"):
        damaged = solve()
    assert len(_warnings(caplog)) == 1 and str(folder) in _warnings(caplog)[0]
    assert not any(k.compiled for k in kernels._KERNELS.values())
    assert damaged.status == reference.status == "optimal"
    assert damaged.cost == reference.cost
    np.testing.assert_array_equal(damaged.x, reference.x)
