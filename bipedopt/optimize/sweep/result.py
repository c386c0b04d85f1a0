"""The result of a sweep: one record per solved speed, its CSV/JSON form and its ranges.

A :class:`SweepResult` holds one :class:`SweepPoint` per speed (the best of its records,
:func:`_unique`) and answers the paper's Fig. 8 questions: the feasible speed ranges
(:meth:`SweepResult.feasible_intervals`) and the constraint families that end them
(:meth:`SweepResult.binding_at_ends`). The CSV columns (:data:`COLUMNS`) are those the
sweep's file store appends to, so a result reads back from either file.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from bipedopt.constraints import LIMITS
from bipedopt.exceptions import ParameterError

COLUMNS = ("speed", "status", "cost", "step_length", "ds_duration", "limit_scale",
           "binding", "source", "seconds", "iterations")
LIMIT_FAMILIES = LIMITS
"""The limit families a sweep reports when they bind (:data:`bipedopt.constraints.LIMITS`)."""


@dataclass
class SweepPoint:
    """One solved speed.

    Attributes:
        speed: [m/s].
        status: ``"optimal"``, ``"infeasible"`` or ``"failed"``.
        cost: criterion (8) (at λ* for an infeasible speed).
        step_length, ds_duration: d and T_DS [m, s].
        limit_scale: λ* (<= 1 feasible).
        binding: the constraint families that bind (optimal: margin ~ 0) or stay
            violated (infeasible), most relevant first.
        source: how it was solved (``"seed"``, ``"up"``, ``"down"``, ``"bisect"``;
            ``"retry"``: warm from the walk's last optimal gait, ``"restart"``: from
            the built-in guess; ``" (retry tried)"`` or ``" (restart tried)"``
            appended when those found nothing better).
        seconds, iterations: solve effort (every attempt: warm and restart).
    """

    speed: float
    status: str
    cost: float
    step_length: float
    ds_duration: float
    limit_scale: float
    binding: list[str]
    source: str
    seconds: float
    iterations: int

    def row(self) -> dict:
        """The CSV row."""
        out = asdict(self)
        out["binding"] = ";".join(self.binding)
        return out

    @classmethod
    def from_row(cls, row: dict) -> SweepPoint:
        """Parse a CSV row."""
        return cls(speed=float(row["speed"]), status=row["status"], cost=float(row["cost"]),
                   step_length=float(row["step_length"]), ds_duration=float(row["ds_duration"]),
                   limit_scale=float(row["limit_scale"]),
                   binding=[b for b in row["binding"].split(";") if b], source=row["source"],
                   seconds=float(row["seconds"]), iterations=int(float(row["iterations"])))


def _binding(sol) -> list[str]:
    """Families that bind (optimal) or stay violated (infeasible), by margin."""
    if sol.status == "infeasible" and sol.violated:
        return [f for f in LIMIT_FAMILIES if f in sol.violated]
    tight = []
    for family, (margin, _) in sorted(sol.margins.items(), key=lambda kv: kv[1][0]):
        if family in LIMIT_FAMILIES and margin < 1e-4:
            tight.append(family)
    return tight


def _rank(p: SweepPoint) -> tuple[int, float]:
    """Preference among records of one speed (smaller first).

    Optimal (lower cost first), then infeasible (lower λ* first), then failed.
    """
    if p.status == "optimal":
        return 0, p.cost
    if p.status == "infeasible":
        return 1, p.limit_scale if math.isfinite(p.limit_scale) else math.inf
    return 2, 0.0


def _unique(points: list[SweepPoint]) -> list[SweepPoint]:
    """One record per speed: the best (see :func:`_rank`; the earlier one on a tie)."""
    by_speed: dict[float, SweepPoint] = {}
    for p in points:
        key = round(p.speed, 9)
        if key not in by_speed or _rank(p) < _rank(by_speed[key]):
            by_speed[key] = p
    return list(by_speed.values())


def _knots_dict(knots):
    """Knot counts as ``{"ss": .., "ds": ..}`` (None stays None: the paper's)."""
    if knots is None:
        return None
    if isinstance(knots, dict):
        return dict(knots)
    ss, ds = (knots.ss, knots.ds) if hasattr(knots, "ss") else knots
    return {"ss": int(ss), "ds": int(ds)}


def _read_rows(path: Path) -> list[dict]:
    """The rows of a sweep CSV (``gait`` and :data:`COLUMNS`) that hold a speed."""
    with path.open(newline="") as f:
        return [r for r in csv.DictReader(f) if r.get("speed")]


@dataclass
class SweepResult:
    """All the points of a sweep of one gait, sorted by speed.

    Attributes:
        gait: gait name.
        knots: knot counts.
        points: the solved speeds.
        missing: speeds that were asked for but not solved (interrupted sweep).
    """

    gait: str
    knots: dict | None
    points: list[SweepPoint] = field(default_factory=list)
    missing: list[float] = field(default_factory=list)

    def __post_init__(self):
        self.points = sorted(_unique(self.points), key=lambda p: p.speed)

    def _array(self, name: str) -> np.ndarray:
        return np.array([getattr(p, name) for p in self.points])

    @property
    def speeds(self) -> np.ndarray:
        """Speeds [m/s]."""
        return self._array("speed")

    @property
    def status(self) -> np.ndarray:
        """Status per speed."""
        return self._array("status")

    @property
    def cost(self) -> np.ndarray:
        """Criterion (8) per speed."""
        return self._array("cost")

    @property
    def step_length(self) -> np.ndarray:
        """Step length d per speed [m]."""
        return self._array("step_length")

    @property
    def ds_duration(self) -> np.ndarray:
        """T_DS per speed [s]."""
        return self._array("ds_duration")

    @property
    def limit_scale(self) -> np.ndarray:
        """λ* per speed."""
        return self._array("limit_scale")

    def feasible_intervals(self) -> list[tuple[float, float]]:
        """Maximal runs of consecutive optimal speeds, as (lowest, highest) [m/s]."""
        out, start, last = [], None, None
        for p in self.points:
            if p.status == "optimal":
                start = p.speed if start is None else start
                last = p.speed
            elif start is not None:
                out.append((start, last))
                start = None
        if start is not None:
            out.append((start, last))
        return out

    def binding_at_ends(self) -> list[dict]:
        """For each end of each feasible interval, the families that stop it.

        Taken from the first *infeasible* speed beyond that end (its violated
        families); speeds in between whose solve or certification failed are listed
        as ``"failed"``. When no infeasible speed follows (the end of the swept list,
        or only failures), the end point's own binding families are given. Each
        entry: ``{"speed", "end": "low"|"high", "families", "beyond", "failed"}``.
        """
        speeds = list(self.speeds)
        out = []
        for lo, hi in self.feasible_intervals():
            for end, speed, step in (("low", lo, -1), ("high", hi, 1)):
                j = speeds.index(speed) + step
                failed, beyond = [], None
                while 0 <= j < len(self.points) and self.points[j].status != "optimal":
                    if self.points[j].status == "infeasible":
                        beyond = self.points[j]
                        break
                    failed.append(self.points[j].speed)
                    j += step
                families = beyond.binding if beyond is not None else \
                    self.points[speeds.index(speed)].binding
                out.append({"speed": speed, "end": end, "families": list(families),
                            "beyond": beyond.speed if beyond is not None else None,
                            "failed": failed})
        return out

    # -- persistence --------------------------------------------------------------------

    def to_csv(self, path) -> Path:
        """Write all points (with a header) to ``path``."""
        path = Path(path)
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["gait", *COLUMNS])
            writer.writeheader()
            for p in self.points:
                writer.writerow({"gait": self.gait, **p.row()})
        return path

    def to_json(self, path) -> Path:
        """Write the result (points, intervals, binding ends) as JSON."""
        path = Path(path)
        path.write_text(json.dumps({
            "gait": self.gait, "knots": self.knots, "points": [p.row() for p in self.points],
            "missing": self.missing, "feasible_intervals": self.feasible_intervals(),
            "binding_at_ends": self.binding_at_ends()}, indent=1))
        return path

    @classmethod
    def load(cls, path, gait: str | None = None) -> SweepResult:
        """Read a CSV written by :meth:`to_csv` or by a sweep's ``out=`` (or a JSON)."""
        path = Path(path)
        if not path.is_file():
            raise ParameterError("path", str(path), "an existing sweep CSV or JSON file")
        if path.suffix == ".json":
            data = json.loads(path.read_text())
            return cls(data["gait"], data.get("knots"),
                       [SweepPoint.from_row(r) for r in data["points"]], data.get("missing", []))
        rows = _read_rows(path)
        gaits = sorted({r["gait"] for r in rows})
        if gait is None and len(gaits) > 1:
            raise ParameterError("gait", None, f"one of {gaits} (the file holds several gaits)")
        name = gait or (gaits[0] if gaits else "")
        return cls(name, None, [SweepPoint.from_row(r) for r in rows if r["gait"] == name])

    def plot(self, ax=None, label: str | None = None, color=None):
        """Cost (8) against speed, feasible points filled, the others hollow.

        Drawn by :func:`bipedopt.viz.plot_sweep`; returns the axes.
        """
        from bipedopt.viz.sweep_plots import plot_sweep

        return plot_sweep(self, ax, label=label, color=color)


def plot_sweeps(results, ax=None, path=None):
    """Fig. 8: the criterion against speed for several gaits, feasible ranges shaded.

    Drawn by :func:`bipedopt.viz.plot_sweeps` (imported here on first use, so that
    importing the sweep does not import matplotlib); returns the figure.
    """
    from bipedopt.viz.sweep_plots import plot_sweeps as draw

    return draw(results, ax=ax, path=path)
