"""Kernels compiled to machine code (bipedopt.optimize.compiled).

Reference: the same kernels on CasADi's virtual machine, which the compiled code must
reproduce to the last bit (same operations, same order).
"""

import hashlib
import os
import time
from collections import OrderedDict

import casadi as ca
import numpy as np
import pytest

from bipedopt.optimize import compiled, kernels
from bipedopt.optimize.guess import initial_guess
from bipedopt.optimize.kernels import kernel_derivatives
from bipedopt.optimize.problem import build_problem


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty kernel cache, compiling enabled, no kernel known to the process."""
    monkeypatch.setenv("BIPEDOPT_CACHE", str(tmp_path))
    monkeypatch.setenv("BIPEDOPT_COMPILE", "1")
    monkeypatch.setattr(kernels, "_KERNELS", OrderedDict())
    monkeypatch.setattr(compiled, "_LOADED", {})
    return tmp_path / "kernels"


def _most_shared(problem, monkeypatch):
    """The kernel that serves the most samples (a phase's inner samples), none compiled."""
    with monkeypatch.context() as m:
        m.setattr(compiled, "compile_kernels", lambda kernels, wait=False: [])
        kernel_derivatives(problem)
    return max(((len(groups), kern) for kern, groups in kernels._members(problem).values()),
               key=lambda c: c[0])


def _values(derivatives, problem, rng):
    x = np.r_[initial_guess(problem, 0.6) + 0.01 * rng.standard_normal(problem.nx), 1.1]
    p = [0.6, 0.8, 0.3]
    lam_g = rng.standard_normal(problem.ng)
    out = []
    for name, args in (("hess_lag", (x, p, 0.7, lam_g)), ("jac_g", (x, p)), ("grad_f", (x, p))):
        res = derivatives[name](*args)
        out += [np.array(ca.densify(r)) for r in (res if isinstance(res, tuple) else [res])]
    return out


@pytest.mark.slow
def test_compiled_kernels_give_the_virtual_machines_bits(cache, hydroid, monkeypatch):
    problem = build_problem("heel-toe", robot=hydroid)
    members, kern = _most_shared(problem, monkeypatch)
    assert members == 15 and not kern.compiled  # the inner double-support samples
    assert compiled.compile_kernels([(kern.name, kern.signature)], wait=True) == [kern.name]
    record = compiled.read_record(cache, kern.name)
    assert {attr: status[0] for attr, status in record.items()} == \
        {"hess": "so", "jac": "so", "grad": "so"}
    for attr, (_, size, digest) in record.items():  # each library's size and SHA-256
        data = (cache / f"{kern.name}_{attr}.so").read_bytes()
        assert (len(data), hashlib.sha256(data).hexdigest()) == (int(size), digest)
    assert not list(cache.glob("*.c")) and not list(cache.glob("*.lock"))
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # (no build folder)
    vm_hess = kern.hess
    assert not kern.upgrade() and kern.compiled  # the process's kernel takes it up
    assert kern.hess is not vm_hess and kern.hess.sparsity_out(0) == vm_hess.sparsity_out(0)

    # a new process's view: the kernel comes compiled from the cache, the others do not
    monkeypatch.setattr(kernels, "_KERNELS", OrderedDict())
    fast = kernel_derivatives(problem)
    assert [k.compiled for k in kernels._KERNELS.values()].count(True) == 1
    assert isinstance(kernels._KERNELS[next(k for k, v in kernels._KERNELS.items()
                                            if v.compiled)].hess, ca.Function)
    monkeypatch.setenv("BIPEDOPT_COMPILE", "0")
    monkeypatch.setattr(kernels, "_KERNELS", OrderedDict())
    slow = kernel_derivatives(problem)
    assert not any(k.compiled for k in kernels._KERNELS.values())
    for a, b in zip(_values(fast, problem, np.random.default_rng(3)),
                    _values(slow, problem, np.random.default_rng(3)), strict=True):
        assert np.array_equal(a, b)


@pytest.mark.slow
def test_a_record_that_does_not_fit_its_kernel_is_ignored(cache, hydroid, monkeypatch):
    """A kernel on the virtual machine takes up its compiled Functions only if they are
    its own (here a stand-in record: every Function "none")."""
    problem = build_problem("heel-toe", robot=hydroid)
    _, kern = _most_shared(problem, monkeypatch)
    assert kern.upgrade()  # still missing
    cache.mkdir(parents=True)
    (cache / f"{kern.name}.done").write_text("hess none\njac none\ngrad none\n")
    assert not kern.upgrade() and not kern.compiled  # not this kernel's: kept as it is


@pytest.mark.slow
def test_a_failed_compilation_is_not_retried(cache, hydroid, monkeypatch):
    problem = build_problem("heel-toe", robot=hydroid)
    _, kern = _most_shared(problem, monkeypatch)
    monkeypatch.setenv("CC", "false")  # a "compiler" that always fails
    assert compiled.compile_kernels([(kern.name, kern.signature)], wait=True) == [kern.name]
    assert (cache / f"{kern.name}.failed").exists()
    assert not list(cache.glob("*.so")) and not (cache / f"{kern.name}.done").exists()
    assert compiled.compile_kernels([(kern.name, kern.signature)], wait=True) == []
    assert compiled.load(kern.name) is None


def test_nothing_is_compiled_without_a_compiler_or_when_disabled(cache, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-bipedopt")
    assert compiled.compile_kernels([("kabc", "1 rows x")]) == []
    monkeypatch.setenv("CC", "cc")
    monkeypatch.setenv("BIPEDOPT_COMPILE", "0")
    assert compiled.compile_kernels([("kabc", "1 rows x")]) == []
    assert not cache.exists()
    cache.mkdir(parents=True)
    (cache / "kabc.done").write_text("hess none\njac none\ngrad none\n")
    assert compiled.load("kabc") is None  # disabled: not even loaded
    monkeypatch.setenv("BIPEDOPT_COMPILE", "1")
    assert compiled.load("kabc") == {"hess": None, "jac": None, "grad": None}


def test_a_kernel_being_compiled_is_left_to_its_process_unless_the_lock_is_stale(cache):
    cache.mkdir(parents=True)
    lock = cache / "kabc.lock"
    lock.touch()
    assert not compiled._take_lock(lock)  # another process compiles it
    old = time.time() - 2 * compiled.STALE_LOCK
    os.utime(lock, (old, old))
    assert compiled._take_lock(lock) and time.time() - lock.stat().st_mtime < 60


@pytest.mark.slow
def test_precompile_waits_for_every_kernel_and_counts_the_failures(cache, hydroid,
                                                                     monkeypatch):
    """With a "compiler" that always fails, every kernel ends on the virtual machine:
    precompile returns once each has failed, and says how many are missing."""
    from bipedopt.optimize.kernels import precompile

    monkeypatch.setenv("CC", "false")
    problem = build_problem("heel-toe", robot=hydroid)
    counts = precompile([problem], timeout=600)
    assert counts == {"kernels": 7, "compiled": 0, "missing": 7}  # 6 sample kinds, the rest
    assert len(list(cache.glob("*.failed"))) == 7 and not list(cache.glob("*.lock"))
