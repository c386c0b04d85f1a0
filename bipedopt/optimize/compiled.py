"""Kernels compiled to machine code and kept on disk (for :mod:`bipedopt.optimize.kernels`).

CasADi's virtual machine evaluates a kernel's Hessian several times slower than the same
code compiled, but compiling one takes seconds. So a kernel is compiled once per
machine, in the background, and kept in the cache directory; every later problem (in
this process or another) with the same kernel loads it (``casadi.external``). Compiled
code gives the virtual machine's results to the last bit (the same operations in the
same order: no fast-math, and x86-64's default ``cc`` does not contract into FMA), so
whether a kernel is compiled yet changes how fast a solve is, never its result (tested).

The first process to meet a kernel writes it (serialized) to the cache, takes a lock
file and starts one detached, niced process (``python -m
bipedopt.optimize.compiled``) that differentiates, generates C and compiles its new
kernels one after another, on one core: it outlives the process that started it, and a
half-written library is never loaded (each is moved into place when complete; a
failed compilation leaves a ``.failed`` marker and is not retried).

Environment:
    ``BIPEDOPT_CACHE``: the cache directory (default ``$XDG_CACHE_HOME/bipedopt`` or
    ``~/.cache/bipedopt``); kernels go to its ``kernels/`` subdirectory.
    ``BIPEDOPT_COMPILE``: ``0`` never compiles nor loads (the virtual machine only).
    ``CC``: the C compiler (default ``cc``); without one, nothing is compiled.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca

log = logging.getLogger("bipedopt")

FLAGS = ("-O1", "-shared", "-fPIC")
"""Compiler flags. -O1: on these straight-line kernels higher levels compile several
times longer and give no faster code."""
MAX_INSTRUCTIONS = 400_000
"""Larger Functions stay on the virtual machine: the compile time grows faster than the
instruction count, and the gain of compiling shrinks; a sample's kernels have 2-32 k."""
STALE_LOCK = 900.0
"""A lock file older than this [s] is from a compilation that died: it is retaken."""
ATTRIBUTES = ("hess", "jac", "grad")

_LOADED: dict[str, ca.Function] = {}


def cache_dir() -> Path:
    """The directory of the compiled kernels (see the module's environment variables)."""
    root = os.environ.get("BIPEDOPT_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
        root = os.path.join(base, "bipedopt")
    return Path(root) / "kernels"


def enabled() -> bool:
    """Whether kernels are compiled and loaded (``BIPEDOPT_COMPILE`` is not ``0``)."""
    return os.environ.get("BIPEDOPT_COMPILE", "1") != "0"


FORMAT = 1
"""Version of what a compiled kernel holds (:func:`differentiate`'s Functions): part of
each kernel's name, so that a change to them makes new names."""


def differentiate(signature: str) -> dict[str, ca.Function | None]:
    """The derivative Functions of a kernel, built from its signature alone.

    The signature (written by :mod:`bipedopt.optimize.kernels`) is ``"<nr> cost|rows
    <primal>"``: the number of rows, whether a cost term follows them, and the kernel's
    Function ``out(x, v)`` serialized. Built from that text only, the Functions are the
    same in every process: the child that compiles a kernel compiles what its parent
    evaluates on the virtual machine.

    Returns:
        ``hess``: (x, v, lam) -> triu of the Hessian of lam^T out; ``jac``: (x, v) ->
        (rows, d rows / d x), None without rows; ``grad``: (x, v) -> (term, d term / d x),
        None without a cost term.
    """
    nr, cost, text = signature.split(" ", 2)
    nr, primal = int(nr), ca.Function.deserialize(text)
    x, v = ca.SX.sym("x", primal.size1_in(0)), ca.SX.sym("v")
    out = primal.call([x, v])[0]
    lam = ca.SX.sym("lam", out.shape[0])
    rows, term = out[:nr], out[nr:]
    return {
        "hess": ca.Function("kernel_hess", [x, v, lam],
                            [ca.triu(ca.hessian(ca.dot(lam, out), x)[0])]),
        "jac": ca.Function("kernel_jac", [x, v], [rows, ca.jacobian(rows, x)]) if nr else None,
        "grad": ca.Function("kernel_grad", [x, v], [term, ca.jacobian(term, x)])
        if cost == "cost" else None,
    }


def kernel_name(signature: str) -> str:
    """The file name of a kernel.

    A hash of its signature (its serialized Function and layout), :data:`FORMAT`,
    CasADi's version and the flags.
    """
    text = f"{FORMAT} {ca.__version__} {' '.join(FLAGS)} {signature}"
    return "k" + hashlib.sha256(text.encode()).hexdigest()[:32]


def _external(lib: str, function: str) -> ca.Function | None:
    if lib not in _LOADED:
        path = cache_dir() / f"{lib}.so"
        try:
            _LOADED[lib] = ca.external(function, str(path))
        except RuntimeError as err:  # (missing, another platform's, or damaged)
            log.warning("cannot load the compiled kernel %s (%s): using CasADi's virtual "
                        "machine", path, err)
            return None
    return _LOADED[lib]


def load(name: str) -> dict[str, ca.Function | None] | None:
    """The compiled derivative Functions of kernel ``name``, or None unless all are.

    The Functions are :func:`differentiate`'s. Reads the kernel's ``.done`` record
    (``attribute status`` lines, status ``so``, ``none`` (no such Function) or ``vm``
    (left to the virtual machine)).
    """
    if not enabled():
        return None
    try:
        record = (cache_dir() / f"{name}.done").read_text().split()
    except FileNotFoundError:
        return None
    status = dict(zip(record[::2], record[1::2], strict=True))
    if set(status) != set(ATTRIBUTES) or "vm" in status.values():
        return None
    out = {}
    for attr in ATTRIBUTES:
        out[attr] = None if status[attr] == "none" else \
            _external(f"{name}_{attr}", f"kernel_{attr}")
        if status[attr] == "so" and out[attr] is None:
            return None
    return out


def _take_lock(lock: Path) -> bool:
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        try:
            if time.time() - lock.stat().st_mtime < STALE_LOCK:
                return False  # another process compiles it
            lock.unlink()
        except FileNotFoundError:
            pass
        return _take_lock(lock)
    os.close(fd)
    return True


def compiler() -> str | None:
    """The C compiler's path (``CC``, default ``cc``), or None."""
    return shutil.which(os.environ.get("CC", "cc"))


def compile_kernels(kernels: list[tuple[str, str]], wait: bool = False) -> list[str]:
    """Start compiling the kernels ``[(name, signature)]`` not compiled nor being compiled.

    Writes each one's signature to the cache and starts one detached process that
    compiles them in turn (``wait``: and waits for it). Returns the names started
    (none when compiling is disabled or there is no C compiler).
    """
    if not enabled() or not kernels:
        return []
    if compiler() is None:
        log.info("no C compiler (CC=%s): kernels run on CasADi's virtual machine",
                 os.environ.get("CC", "cc"))
        return []
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    started = []
    for name, signature in kernels:
        if name in started or any((folder / f"{name}{e}").exists() for e in (".done", ".failed")) \
                or not _take_lock(folder / f"{name}.lock"):
            continue  # (compiled, failed before, or being compiled)
        (folder / f"{name}.kernel").write_text(signature)
        started.append(name)
    if started:
        nice = ["nice", "-n", "10"] if shutil.which("nice") else []  # (solves come first)
        proc = subprocess.Popen([*nice, sys.executable, "-m", "bipedopt.optimize.compiled",
                                 *started], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True, env={**os.environ,
                                                             "BIPEDOPT_CACHE":
                                                             str(folder.parent)})
        log.info("compiling %d kernels in the background into %s", len(started), folder)
        if wait:
            proc.wait()
    return started


def _compile(name: str) -> None:
    """Differentiate, generate and compile the kernel ``name`` of the cache (the child)."""
    folder = cache_dir()
    source, lock = folder / f"{name}.kernel", folder / f"{name}.lock"
    try:
        record = []
        for attr, fn in differentiate(source.read_text()).items():
            if fn is None or fn.n_instructions() > MAX_INSTRUCTIONS:
                record.append(f"{attr} {'none' if fn is None else 'vm'}")
                continue
            lib = f"{name}_{attr}"
            tmp = f"{lib}_{os.getpid()}"  # (a C identifier: the generator names the file)
            gen = ca.CodeGenerator(f"{tmp}.c", {"with_header": False})
            gen.add(fn)  # (its C function has the Function's name: load() asks for it)
            gen.generate(str(folder) + os.sep)
            try:
                subprocess.run([compiler(), *FLAGS, str(folder / f"{tmp}.c"), "-o",
                                str(folder / f"{tmp}.so")], check=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                os.replace(folder / f"{tmp}.so", folder / f"{lib}.so")
            finally:
                for leftover in (f"{tmp}.c", f"{tmp}.so"):
                    (folder / leftover).unlink(missing_ok=True)
            record.append(f"{attr} so")
        (folder / f"{name}.done.tmp").write_text("\n".join(record) + "\n")
        os.replace(folder / f"{name}.done.tmp", folder / f"{name}.done")
    except Exception:  # noqa: BLE001 -- any failure: the virtual machine stays in use
        (folder / f"{name}.failed").touch()
    finally:
        source.unlink(missing_ok=True)
        lock.unlink(missing_ok=True)


if __name__ == "__main__":
    for kernel in sys.argv[1:]:
        _compile(kernel)
