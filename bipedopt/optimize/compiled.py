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
kernels one after another, on one core: it outlives the process that started it. A
failed compilation leaves a ``.failed`` marker and is not retried.

The cache is an accelerator only: it never decides whether a solve runs, nor its result.
Each library is built in a private folder and renamed into place when complete, and the
kernel's record (``<name>.done``, written and renamed last) holds each library's size
and SHA-256; a library is loaded (``dlopen``) only if it matches its record, since
loading a damaged one can kill the process (a truncated library is a ``SIGBUS``). Any
fault of the cache -- missing, read-only, not a folder, a damaged library or record --
leaves the kernel on CasADi's virtual machine (the same results), with one warning per
cache folder and process (the ``bipedopt`` logger) naming the folder. A damaged record
is removed, so that a later solve compiles the kernel again.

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
_WARNED: set[str] = set()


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


FORMAT = 2
"""Version of what a compiled kernel holds (:func:`differentiate`'s Functions) and of its
record (each library's size and hash): part of each kernel's name, so that a change to
either makes new names."""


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


def cache_fault(folder: Path, what: str) -> None:
    """Report a fault of the cache ``folder``: a warning the first time per folder, then info.

    Every fault leaves the kernels concerned on CasADi's virtual machine: the same
    results, more slowly.
    """
    message = "kernel cache %s: %s; kernels run on CasADi's virtual machine (same results)"
    if str(folder) in _WARNED:
        log.info(message, folder, what)
        return
    _WARNED.add(str(folder))
    log.warning(message, folder, what)


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_record(folder: Path, name: str) -> dict[str, tuple[str, ...]] | None:
    """Kernel ``name``'s record: attribute -> (status, [size, sha256]), or None.

    None when there is none (not compiled yet) or it is damaged (a cache fault; the
    record is removed so that the kernel is compiled again). A record has one line per
    attribute of :data:`ATTRIBUTES`: ``<attr> so <size> <sha256>`` (a library),
    ``<attr> none`` (no such Function) or ``<attr> vm`` (left to the virtual machine).
    """
    path = folder / f"{name}.done"
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as err:
        cache_fault(folder, f"cannot read {path.name} ({err})")
        return None
    record = {}
    for line in lines:
        attr, *rest = line.split() or [""]
        well_formed = rest in (["none"], ["vm"]) or (
            len(rest) == 3 and rest[0] == "so" and rest[1].isdigit() and len(rest[2]) == 64)
        if attr not in ATTRIBUTES or attr in record or not well_formed:
            return _damaged(folder, name, f"{path.name} is garbled (line {line[:60]!r})")
        record[attr] = tuple(rest)
    if set(record) != set(ATTRIBUTES):
        return _damaged(folder, name, f"{path.name} lacks {sorted(set(ATTRIBUTES) - set(record))}")
    return record


def _damaged(folder: Path, name: str, what: str) -> None:
    """A fault of kernel ``name``'s files: reported, its record removed (if it can be)."""
    cache_fault(folder, what)
    try:
        (folder / f"{name}.done").unlink(missing_ok=True)
    except OSError:
        pass  # (a read-only cache: the kernel stays on the virtual machine)


def _verified(folder: Path, name: str, lib: str, size: str, digest: str) -> bool:
    """Whether library ``lib`` of kernel ``name`` has the recorded size and SHA-256.

    A missing or different library is damage (:func:`_damaged`: compiled again later).
    """
    try:
        data = (folder / f"{lib}.so").read_bytes()
    except FileNotFoundError:
        _damaged(folder, name, f"{lib}.so is missing")
        return False
    except OSError as err:
        cache_fault(folder, f"cannot read {lib}.so ({err.strerror or err})")
        return False
    if len(data) != int(size) or _digest(data) != digest:
        _damaged(folder, name, f"{lib}.so does not match its record ({len(data)} bytes, "
                               f"recorded {size}: damaged or replaced)")
        return False
    return True


def _external(folder: Path, name: str, attr: str, size: str, digest: str
              ) -> ca.Function | None:
    """The compiled Function ``attr`` of kernel ``name``, if its library is intact."""
    lib = f"{name}_{attr}"
    key = str(folder / lib)
    if key not in _LOADED:
        if not _verified(folder, name, lib, size, digest):
            return None
        try:
            _LOADED[key] = ca.external(f"kernel_{attr}", str(folder / f"{lib}.so"))
        except RuntimeError as err:  # (another platform's)
            cache_fault(folder, f"cannot load {lib}.so ({_first_line(err)})")
            return None
    return _LOADED[key]


def _first_line(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def load(name: str, shape: tuple[int, int, bool] | None = None
         ) -> dict[str, ca.Function | None] | None:
    """The compiled derivative Functions of kernel ``name``, or None unless all are.

    The Functions are :func:`differentiate`'s. Reads the kernel's record
    (:func:`read_record`) and loads each library that matches it; any fault of the cache
    gives None (the virtual machine) and a warning (:func:`cache_fault`).

    Args:
        name: the kernel's name (:func:`kernel_name`).
        shape: ``(variables, rows, cost)`` of the kernel: the libraries must have its
            inputs and outputs (:func:`fits`), or they are not its own (a cache fault).
    """
    if not enabled():
        return None
    folder = cache_dir()
    record = read_record(folder, name)
    if record is None or any(status[0] == "vm" for status in record.values()):
        return None
    out = {}
    for attr in ATTRIBUTES:
        status = record[attr]
        out[attr] = None if status[0] == "none" else \
            _external(folder, name, attr, *status[1:])
        if status[0] == "so" and out[attr] is None:
            return None
    if shape is not None and not fits(out, *shape):
        _damaged(folder, name, f"the libraries of {name} are not its kernel's (their "
                               f"inputs and outputs differ)")
        return None
    return out


def fits(fns: dict[str, ca.Function | None], nx: int, nr: int, cost: bool) -> bool:
    """Whether ``fns`` have the inputs and outputs of :func:`differentiate`'s Functions.

    Of a kernel of ``nx`` variables, ``nr`` rows and a cost term if ``cost``.
    """
    nout = nr + int(cost)
    shapes = {"hess": ([(nx, 1), (1, 1), (nout, 1)], [(nx, nx)]),
              "jac": ([(nx, 1), (1, 1)], [(nr, 1), (nr, nx)]) if nr else None,
              "grad": ([(nx, 1), (1, 1)], [(1, 1), (1, nx)]) if cost else None}
    for attr, want in shapes.items():
        fn = fns[attr]
        if (fn is None) != (want is None):
            return False
        if fn is not None and (
                [fn.size_in(i) for i in range(fn.n_in())] != want[0]
                or [fn.size_out(i) for i in range(fn.n_out())] != want[1]):
            return False
    return True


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


def compiling(name: str) -> bool:
    """Whether kernel ``name`` is being compiled: its lock is held and not stale.

    The compiler removes its lock last, after the kernel's record or ``.failed`` marker
    and its temporary files: until then it is still at work (a caller waiting for it
    would find its files half cleaned up). A lock older than :data:`STALE_LOCK` is a
    dead compiler's, and a kernel without a lock is not compiling.
    """
    try:
        age = time.time() - (cache_dir() / f"{name}.lock").stat().st_mtime
    except OSError:  # (no lock, or no readable cache)
        return False
    return age < STALE_LOCK


def compiler() -> str | None:
    """The C compiler's path (``CC``, default ``cc``), or None."""
    return shutil.which(os.environ.get("CC", "cc"))


def compile_kernels(kernels: list[tuple[str, str]], wait: bool = False) -> list[str]:
    """Start compiling the kernels ``[(name, signature)]`` not compiled nor being compiled.

    Writes each one's signature to the cache and starts one detached process that
    compiles them in turn (``wait``: and waits for it). Returns the names started
    (none when compiling is disabled, there is no C compiler, or the cache cannot be
    written: a cache fault, :func:`cache_fault`).
    """
    if not enabled() or not kernels:
        return []
    if compiler() is None:
        log.info("no C compiler (CC=%s): kernels run on CasADi's virtual machine",
                 os.environ.get("CC", "cc"))
        return []
    folder = cache_dir()
    started: list[str] = []
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _claim(folder, kernels, started)
        if started:
            _start_compiler(folder, started, wait)
    except OSError as err:
        where = f": {err.filename}" if err.filename else ""
        cache_fault(folder, f"cannot compile kernels there ({err.strerror or err}{where})")
        _release(folder, started)
        return []
    return started


def _claim(folder: Path, kernels: list[tuple[str, str]], started: list[str]) -> None:
    """Lock each kernel not compiled, failed nor being compiled, and write its signature.

    Appends the names claimed to ``started`` (as they are claimed: a fault midway leaves
    them there for :func:`_release`).
    """
    for name, signature in kernels:
        if name in started or any((folder / f"{name}{e}").exists() for e in (".done", ".failed")) \
                or not _take_lock(folder / f"{name}.lock"):
            continue  # (compiled, failed before, or being compiled)
        started.append(name)
        _write_atomically(folder / f"{name}.kernel", signature.encode())


def _release(folder: Path, names: list[str]) -> None:
    """Drop the locks and signatures of ``names`` (their compilation will not run)."""
    for name in names:
        for suffix in (".kernel", ".lock"):
            try:
                (folder / f"{name}{suffix}").unlink(missing_ok=True)
            except OSError:
                pass  # (a stale lock is retaken after STALE_LOCK)


def _start_compiler(folder: Path, names: list[str], wait: bool) -> None:
    """Start the detached, niced process that compiles ``names`` (``wait``: wait for it)."""
    nice = ["nice", "-n", "10"] if shutil.which("nice") else []  # (solves come first)
    proc = subprocess.Popen([*nice, sys.executable, "-m", "bipedopt.optimize.compiled",
                             *names], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True,
                            env={**os.environ, "BIPEDOPT_CACHE": str(folder.parent)})
    log.info("compiling %d kernels in the background into %s", len(names), folder)
    if wait:
        proc.wait()


def _write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file renamed into place."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _compile(name: str) -> None:
    """Differentiate, generate and compile the kernel ``name`` of the cache (the child).

    Each library is built in a private folder (so concurrent compilers of one kernel
    never share a file) and renamed into place; the record, with each library's size and
    SHA-256, is renamed into place last.
    """
    folder = cache_dir()
    source, lock = folder / f"{name}.kernel", folder / f"{name}.lock"
    work = folder / f".{name}.{os.getpid()}"
    try:
        work.mkdir()
        record = [_compile_one(folder, work, f"{name}_{attr}", fn)
                  for attr, fn in differentiate(source.read_text()).items()]
        _write_atomically(folder / f"{name}.done",
                          "".join(f"{attr} {status}\n" for attr, status in
                                  zip(ATTRIBUTES, record, strict=True)).encode())
    except Exception:  # noqa: BLE001 -- any failure: the virtual machine stays in use
        # (a concurrent compiler that finished first removed the signature this one
        # reads: its record stands, and this failure is none)
        try:
            if not (folder / f"{name}.done").exists():
                (folder / f"{name}.failed").touch()
        except OSError:
            pass
    finally:
        shutil.rmtree(work, ignore_errors=True)
        for path in (source, lock):
            try:
                path.unlink(missing_ok=True)
            except OSError:
                pass


def _compile_one(folder: Path, work: Path, lib: str, fn: ca.Function | None) -> str:
    """Compile Function ``fn`` into library ``lib`` of ``folder``; its record's status.

    Returns ``"so <size> <sha256>"``, ``"none"`` (no Function) or ``"vm"`` (too large).
    """
    if fn is None or fn.n_instructions() > MAX_INSTRUCTIONS:
        return "none" if fn is None else "vm"
    gen = ca.CodeGenerator(f"{lib}.c", {"with_header": False})  # (lib: a C identifier)
    gen.add(fn)  # (its C function has the Function's name: load() asks for it)
    gen.generate(str(work) + os.sep)
    subprocess.run([compiler(), *FLAGS, str(work / f"{lib}.c"), "-o", str(work / f"{lib}.so")],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    data = (work / f"{lib}.so").read_bytes()
    os.replace(work / f"{lib}.so", folder / f"{lib}.so")
    return f"so {len(data)} {_digest(data)}"


if __name__ == "__main__":
    for kernel in sys.argv[1:]:
        _compile(kernel)
