"""The sweep's file store: the ``out`` CSV and the solutions saved beside it.

Every finished point is appended to the CSV as soon as it is solved, under an exclusive
lock (work units in several processes append to one file), and its solution is saved in
``<out>.solutions/`` (``<gait>_<speed>[tag].npz``). A re-run with the same ``out`` reads
both back: the stored speeds are not solved again, and their solutions warm-start their
neighbours.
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
            if not self.path.exists() or self.path.stat().st_size == 0:
                with self.path.open("w", newline="") as f:
                    csv.DictWriter(f, fieldnames=["gait", *COLUMNS]).writeheader()

    def done(self) -> dict[float, SweepPoint]:
        """Rounded speed -> the best stored record of this gait."""
        if self.path is None:
            return {}
        points = _unique([SweepPoint.from_row(r) for r in _read_rows(self.path)
                          if r["gait"] == self.gait])
        return {round(p.speed, 9): p for p in points}

    def sources(self, prefix: str) -> dict[float, str]:
        """Speed -> source of the rows whose source starts with ``prefix``."""
        if self.path is None:
            return {}
        return {round(float(r["speed"]), 9): r["source"] for r in _read_rows(self.path)
                if r["gait"] == self.gait and r["source"].startswith(prefix)}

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
