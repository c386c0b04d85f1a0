"""The sweep's file store: the ``out`` CSV and the solutions saved beside it.

Every finished point is appended to the CSV as soon as it is solved, under an exclusive
lock (work units in several processes append to one file), and its solution is saved in
``<out>.solutions/`` (``<gait>_<speed>[tag].npz``). A re-run with the same ``out`` reads
both back: the stored speeds are not solved again, and their solutions warm-start their
neighbours. A file written without the typed columns (:data:`COLUMNS`) is rewritten with
them when a store opens it, so that the rows appended after it keep their columns.
"""

from __future__ import annotations

import csv
import fcntl
from pathlib import Path

from bipedopt.optimize.sweep.result import COLUMNS, SweepPoint, _read_rows, _unique
from bipedopt.solution import load_solution


class _Store:
    """The ``out`` CSV (appended under a lock) and the solutions directory.

    With ``out=None`` the store holds nothing: appends are dropped, lookups are empty.
    """

    def __init__(self, out, gait: str):
        self.gait = gait
        self.path = Path(out) if out is not None else None
        self.dir = self.path.with_name(self.path.name + ".solutions") if self.path else None
        if self.path is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
            self.path.touch()
            self._write_header()

    def _write_header(self) -> None:
        """Give an empty file the header, an older one the typed columns (under the lock)."""
        with self.path.open("r+", newline="") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            header = f.readline()
            if header.strip() != ",".join(["gait", *COLUMNS]):
                f.seek(0)
                rows = list(csv.DictReader(f)) if header else []
                f.seek(0)
                f.truncate()
                writer = csv.DictWriter(f, fieldnames=["gait", *COLUMNS])
                writer.writeheader()
                for r in rows:
                    if r.get("speed"):
                        writer.writerow({"gait": r["gait"], **SweepPoint.from_row(r).row()})
            f.flush()
            fcntl.flock(f, fcntl.LOCK_UN)

    def records(self) -> list[SweepPoint]:
        """Every stored record of this gait, in file order."""
        if self.path is None:
            return []
        return [SweepPoint.from_row(r) for r in _read_rows(self.path) if r["gait"] == self.gait]

    def done(self) -> dict[float, SweepPoint]:
        """Rounded speed -> the best stored record of this gait."""
        return {round(p.speed, 9): p for p in _unique(self.records())}

    def solution_path(self, speed: float, tag: str = "") -> Path | None:
        """Where the solution at ``speed`` (of the record kind ``tag``) is saved."""
        return None if self.dir is None else self.dir / f"{self.gait}_{speed:.6f}{tag}.npz"

    def append(self, point: SweepPoint, sol, tag: str = "") -> None:
        """Save ``sol`` (unless None), then append ``point``'s row under the lock."""
        if self.path is None:
            return
        if sol is not None:
            sol.save(self.solution_path(point.speed, tag))
        with self.path.open("a", newline="") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            csv.DictWriter(f, fieldnames=["gait", *COLUMNS]).writerow({"gait": self.gait,
                                                                       **point.row()})
            f.flush()
            fcntl.flock(f, fcntl.LOCK_UN)

    def load_solution(self, speed: float, tag: str = ""):
        """The saved solution at ``speed``, or None if there is none."""
        path = self.solution_path(speed, tag)
        return load_solution(path) if path is not None and path.exists() else None
