"""The sweep's file store: the ``out`` CSV and the solutions saved beside it.

Every finished point is appended to the CSV as soon as it is solved, and its solution is
saved in ``<out>.solutions/`` (``<gait>_<speed>[tag].npz``). A re-run with the same
``out`` reads both back: the stored speeds are not solved again, and their solutions
warm-start their neighbours. A file written without the typed columns (:data:`COLUMNS`)
is rewritten with them when a store opens it, so that the rows appended after it keep
their columns.

The store stays whole whatever moment a process dies at (killed, out of memory):

- a solution is written to a temporary file and renamed over its name, before its
  record, so that a record's solution is always whole;
- a record is one line, appended by a single write (then flushed to disk) under the
  store's lock (``.lock`` in the solutions folder): a writer killed while writing leaves
  at most a partial last line, which readers ignore with a warning and the next writer
  removes (:meth:`_Store.repair`);
- a solve holds a *claim* on its speed (:meth:`_Store.claim`: a lock on a file in
  ``.claims/``, released when the solve is recorded or its process dies) and looks the
  speed up again once it holds it (:meth:`_Store.finished`): sweeps sharing one store
  never solve a speed twice, and the solution beside a record is that record's;
- a file that is not a sweep CSV (no header, another header) is refused, never
  rewritten.
"""

from __future__ import annotations

import fcntl
import os
import threading
import warnings
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from bipedopt.exceptions import BipedOptError, ParameterError, SolutionFileError
from bipedopt.optimize.sweep.result import (
    COLUMNS,  # noqa: F401 (the columns a store writes, documented above)
    HEADER,
    Origin,
    SweepPoint,
    SweepStoreError,
    _csv_line,
    _parse_csv,
    _points,
    _read_csv,
    _unique,
)
from bipedopt.solution import load_solution, write_atomically

_CONTINUE = ("optimal", "infeasible")
"""Statuses whose stored solution a re-run loads (the others' do not warm-start)."""

_LOCKS: set[int] = set()
"""The descriptors of this process's lock files (the store's lock, its claims).

A lock (``flock``) belongs to an open file, which a forked child shares: a worker
forked while a thread held a lock would hold it until it exits, and every sweep on the
store would wait for it. A forked child closes its copies (:func:`_after_fork`); the
parent's lock is then released when the parent closes its own.
"""
_LOCKS_GUARD = threading.Lock()  # (a fork waits while a descriptor is opened or closed)


def _open_lock(path: Path) -> int:
    """Open the lock file ``path`` (created if missing), registered in :data:`_LOCKS`."""
    with _LOCKS_GUARD:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        _LOCKS.add(fd)
    return fd


def _close_lock(fd: int) -> None:
    """Close a descriptor of :func:`_open_lock` (which releases its lock)."""
    with _LOCKS_GUARD:
        _LOCKS.discard(fd)
        os.close(fd)


def _after_fork() -> None:
    """In a forked child: close the parent's lock descriptors, so as not to hold them."""
    for fd in _LOCKS:
        try:
            os.close(fd)
        except OSError:
            pass
    _LOCKS.clear()
    _LOCKS_GUARD.release()


os.register_at_fork(before=_LOCKS_GUARD.acquire, after_in_parent=_LOCKS_GUARD.release,
                    after_in_child=_after_fork)


def _store_path(out) -> Path | None:
    """``out`` as the store's CSV path (None: no store).

    Raises:
        ParameterError: ``out`` is a directory.
    """
    if out is None:
        return None
    path = Path(out)
    if path.is_dir():
        raise ParameterError("out", str(path), "a CSV file path, not a directory",
                             f"Pass a file in it, e.g. {path / 'sweep.csv'}.")
    return path


class _Store:
    """The ``out`` CSV (appended under a lock) and the solutions directory.

    With ``out=None`` the store holds nothing: appends are dropped, lookups are empty.

    Raises:
        ParameterError: ``out`` is a directory.
        SweepStoreError: ``out`` is not a sweep CSV, or its folder cannot be written.
    """

    def __init__(self, out, gait: str):
        self.gait = gait
        self.path = _store_path(out)
        self.dir = self.path.with_name(self.path.name + ".solutions") if self.path else None
        if self.path is not None:
            try:
                (self.dir / ".claims").mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise SweepStoreError(self.dir, f"cannot create the solutions folder "
                                      f"({err.strerror})", "pass an out= (--out) file in "
                                      "a folder you can write") from err
            with self._locked(fcntl.LOCK_EX):
                self._prepare()

    # -- the CSV --------------------------------------------------------------------------

    @contextmanager
    def _locked(self, mode: int) -> Iterator[None]:
        """Hold the store's lock (``fcntl.LOCK_SH`` to read, ``LOCK_EX`` to write)."""
        fd = _open_lock(self.dir / ".lock")
        try:
            fcntl.flock(fd, mode)
            yield
        finally:
            _close_lock(fd)  # (releases the lock)

    def _prepare(self) -> None:
        """Give a new file its header, an older one the typed columns; repair a cut tail."""
        text = self.path.read_text() if self.path.exists() else ""
        if _csv_header().startswith(text):  # (new, empty, or only part of its header)
            self._replace(_csv_header())
            return
        parsed = _parse_csv(self.path, text)  # (a cut tail: repaired, with a warning)
        if not parsed.typed:
            rows = [_csv_line({"gait": g, **p.row()}) for g, p in _points(self.path,
                                                                           parsed.rows)]
            self._replace(_csv_header() + "".join(rows))
        elif parsed.tail:
            self.repair()
        self._remove_orphans()

    def _replace(self, text: str) -> None:
        """Write the whole CSV as ``text`` (a temporary file renamed over it)."""
        write_atomically(self.path, lambda f: f.write(text.encode()))

    def repair(self) -> None:
        """Cut a partial last line (its writer was killed); under the exclusive lock."""
        with self.path.open("rb+") as f:
            size = f.seek(0, os.SEEK_END)
            if size == 0:
                return
            f.seek(max(0, size - 65536))
            chunk = f.read()
            if chunk.endswith(b"\n") or b"\n" not in chunk:
                return  # (whole; or no line at all in its end: not a cut record)
            keep = size - len(chunk) + chunk.rfind(b"\n") + 1
            warnings.warn(f"{self.path}: removed its incomplete last record (its writer was "
                          f"killed while writing it): {chunk[keep - size:][:60]!r}; its "
                          "speed is solved again", RuntimeWarning, stacklevel=4)
            f.truncate(keep)
            os.fsync(f.fileno())

    def _remove_orphans(self) -> None:
        """Delete the temporary files of processes killed while writing them.

        They are named ``.<name>.<pid>.<tag>.tmp`` (:func:`write_atomically`).
        """
        for tmp in [*self.dir.glob(".*.tmp"), *self.path.parent.glob(f".{self.path.name}.*.tmp")]:
            parts = tmp.name.split(".")
            if len(parts) > 4 and parts[-3].isdigit() and not _alive(int(parts[-3])):
                tmp.unlink(missing_ok=True)

    def records(self) -> list[SweepPoint]:
        """Every stored record of this gait, in file order (a partial last one ignored)."""
        if self.path is None:
            return []
        with self._locked(fcntl.LOCK_SH):
            parsed = _read_csv(self.path)
        return [p for g, p in _points(self.path, parsed.rows) if g == self.gait]

    def done(self) -> dict[float, SweepPoint]:
        """Rounded speed -> the best stored record of this gait."""
        return {round(p.speed, 9): p for p in _unique(self.records())}

    def append(self, point: SweepPoint, sol, tag: str = "") -> None:
        """Save ``sol`` (unless None), then append ``point``'s record.

        Raises:
            SweepStoreError: the file or the solution could not be written (e.g. a full
                disk); the store keeps what it held before.
        """
        if self.path is None:
            return
        try:
            if sol is not None:
                self._save(sol, self.solution_path(point.speed, tag))
            line = _csv_line({"gait": self.gait, **point.row()}).encode()
            with self._locked(fcntl.LOCK_EX):
                self.repair()
                self._write_line(line)
        except (OSError, SolutionFileError) as err:
            reason = err.strerror if isinstance(err, OSError) else err.problem
            raise SweepStoreError(self.path, f"cannot record the point at {point.speed} m/s "
                                  f"({reason or err})", "free space (or fix the permissions) "
                                  "and re-run the same command to resume") from err

    def _write_line(self, line: bytes) -> None:
        """Append ``line`` with one write, then flush it to disk (under the lock)."""
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            view = memoryview(line)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)

    # -- the solutions --------------------------------------------------------------------

    def solution_path(self, speed: float, tag: str = "") -> Path | None:
        """Where the solution at ``speed`` (of the record kind ``tag``) is saved."""
        return None if self.dir is None else self.dir / f"{self.gait}_{speed:.6f}{tag}.npz"

    def _save(self, sol, path: Path) -> None:
        """Save ``sol`` at ``path`` whole (:meth:`GaitSolution.save` writes atomically)."""
        sol.save(path)

    def copy_solution(self, src: Path, dst: Path) -> None:
        """Copy a saved solution over another whole (a temporary file renamed over it)."""
        write_atomically(dst, lambda f: f.write(src.read_bytes()))

    def load_solution(self, speed: float, tag: str = ""):
        """The saved solution at ``speed``, or None if there is none or it is unreadable.

        An unreadable one (damaged by something else than the store, whose writes are
        whole) is warned of: the speeds that would start from it start without it.
        """
        path = self.solution_path(speed, tag)
        if path is None or not path.exists():
            return None
        try:
            return load_solution(path)
        except (BipedOptError, OSError, ValueError, KeyError, EOFError,
                zipfile.BadZipFile) as err:
            warnings.warn(f"{path}: unreadable solution ({type(err).__name__}: {err}); the "
                          "speeds it would warm-start start without it", RuntimeWarning,
                          stacklevel=2)
            return None

    # -- claims ---------------------------------------------------------------------------

    @contextmanager
    def claim(self, speed: float, tag: str = "") -> Iterator[None]:
        """Hold the claim on solving ``speed`` (record kind ``tag``) of this gait.

        Waits while another process (or unit) holds it. A claim is a lock on a file in
        ``.claims/``: the operating system releases it when its holder dies, and the next
        claimant takes it over. Look the speed up again once it is held
        (:meth:`finished`): the holder before may have recorded it.
        """
        if self.path is None:
            yield
            return
        path = self.dir / ".claims" / f"{self.gait}_{speed:.6f}{tag}"
        fd = _lock_file(path)
        try:
            yield
        finally:
            path.unlink(missing_ok=True)  # (while locked: a waiter then locks a new file)
            _close_lock(fd)

    def finished(self, speed: float, origin: Origin) -> tuple | None:
        """``(point, sol)`` of the stored record a solve of ``speed`` would repeat, or None.

        A chain takes any record of the speed. A bisection also finds, at the speeds it
        solves between a range's two ends, the failed records of the chains (the holes it
        bisects across): it takes a failed record only when a bisection made it.
        """
        key = round(speed, 9)
        here = [p for p in self.records() if round(p.speed, 9) == key]
        if not here:
            return None
        best = _unique(here)[0]
        if origin is Origin.BISECTION and best.status == "failed" and \
                not any(p.origin is Origin.BISECTION for p in here):
            return None
        return best, self.load_solution(speed) if best.status in _CONTINUE else None


def _csv_header() -> str:
    return _csv_line(dict(zip(HEADER, HEADER, strict=True)))


def _lock_file(path: Path) -> int:
    """Lock the file ``path`` (created if missing); its descriptor (closing it unlocks).

    A holder deletes the file before it unlocks: a waiter that then holds the lock of a
    deleted file tries again on the path's new file.
    """
    while True:
        fd = _open_lock(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                os.write(fd, f"{os.getpid()}\n".encode())
                return fd
        except FileNotFoundError:
            pass
        except BaseException:  # (e.g. Ctrl-C while waiting)
            _close_lock(fd)
            raise
        _close_lock(fd)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
