"""The result of a sweep: one record per solved speed, its CSV/JSON form and its ranges.

A :class:`SweepResult` holds one :class:`SweepPoint` per speed (the best of its records,
:func:`_unique`) and answers the paper's Fig. 8 questions: the feasible speed ranges
(:meth:`SweepResult.feasible_intervals`) and the constraint families that end them
(:meth:`SweepResult.binding_at_ends`). The CSV columns (:data:`COLUMNS`) are those the
sweep's file store appends to, so a result reads back from either file.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
import warnings
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from bipedopt.constraints import LIMITS
from bipedopt.exceptions import ParameterError, SolutionFileError
from bipedopt.solution import write_atomically

COLUMNS = ("speed", "status", "cost", "step_length", "ds_duration", "limit_scale",
           "binding", "source", "seconds", "iterations", "origin", "start", "start_cost",
           "attempts", "restarts", "relax_round")
"""The CSV columns after ``gait``; ``source`` is :attr:`SweepPoint.source` (words written
from the typed fields after it; a file without them is read from ``source`` alone)."""
HEADER = ("gait", *COLUMNS)
"""A sweep CSV's header."""
_REQUIRED = ("gait", "speed", "status", "cost", "step_length", "ds_duration", "limit_scale",
             "binding", "source", "seconds", "iterations")
"""The columns of every sweep CSV (one without the typed columns has only these)."""
LIMIT_FAMILIES = LIMITS
"""The limit families a sweep reports when they bind (:data:`bipedopt.constraints.LIMITS`)."""


class Origin(Enum):
    """How a sweep point's gait was reached (the start of the solve whose record it keeps)."""

    SEED = "seed"
    """Cold (the built-in guess): a chain's middle speed, or a walk's first speed when the
    middle one failed."""
    WARM = "warm"
    """Warm from the neighbour ``start`` (a step of a chain's walk)."""
    RETRY = "retry"
    """Warm from the walk's last optimal gait, after the neighbour's start found nothing."""
    RESTART = "restart"
    """Cold, after the warm start(s) found nothing."""
    SEED_RETRY = "seed retry"
    """A chain seed whose cold solve failed, solved again warm from a walk's first speed."""
    RELAX = "relax"
    """Warm from the optimal neighbour ``start`` in relaxation round ``relax_round``."""
    BISECTION = "bisect"
    """Warm from the gait on one side of a range end being bisected."""


_LEGACY = {"seed": Origin.SEED, "up": Origin.WARM, "down": Origin.WARM,
           "retry": Origin.RETRY, "restart": Origin.RESTART, "seed retry": Origin.SEED_RETRY,
           "bisect": Origin.BISECTION}
"""The ``source`` words of a file without the typed columns, by origin."""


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
        origin: how the kept gait was reached (an :class:`Origin` or its value).
        seconds, iterations: solve effort (every attempt the record counts).
        start: the speed [m/s] of the gait the first attempt started from (None: cold).
        start_cost: that gait's cost when it was optimal, else None. With ``start`` it
            names the gait: relaxation solves a speed from a neighbour's record once.
        attempts: the solves this record counts (the warm start, a retry, restarts).
        restarts: how many of them were cold restarts.
        relax_round: the relaxation round that solved it (0: before relaxation).
    """

    speed: float
    status: str
    cost: float
    step_length: float
    ds_duration: float
    limit_scale: float
    binding: list[str]
    origin: Origin
    seconds: float
    iterations: int
    start: float | None = None
    start_cost: float | None = None
    attempts: int = 1
    restarts: int = 0
    relax_round: int = 0

    def __post_init__(self):
        self.origin = Origin(self.origin)

    def __repr__(self) -> str:
        return (f"SweepPoint(v={self.speed:.3f} m/s, {self.status}, cost={self.cost:.1f}, "
                f"limit_scale={self.limit_scale:.3f}, {self.source})")

    @property
    def source(self) -> str:
        """How it was solved, in words: origin, round, start, attempts (the CSV column)."""
        words = self.origin.value
        if self.origin is Origin.RELAX:
            words += f" {self.relax_round}"
        if self.start is not None:
            words += f" from {self.start:.6f}"
        if self.attempts > 1:
            words += f" ({self.attempts} attempts, {self.restarts} cold)"
        return words

    def row(self) -> dict:
        """The CSV row."""
        out = asdict(self)
        out.update(binding=";".join(self.binding), origin=self.origin.value,
                   source=self.source)
        for name in ("start", "start_cost"):
            out[name] = "" if out[name] is None else out[name]
        return out

    @classmethod
    def from_row(cls, row: dict) -> SweepPoint:
        """Parse a CSV row (one without the typed columns from its ``source`` words).

        Raises:
            ParameterError: a ``source`` that names no :class:`Origin`.
        """
        typed = _typed_fields(row) if row.get("origin") else _legacy_fields(row["source"])
        return cls(speed=float(row["speed"]), status=row["status"], cost=float(row["cost"]),
                   step_length=float(row["step_length"]), ds_duration=float(row["ds_duration"]),
                   limit_scale=float(row["limit_scale"]),
                   binding=[b for b in row["binding"].split(";") if b],
                   seconds=float(row["seconds"]), iterations=int(float(row["iterations"])),
                   **typed)


def _optional(text) -> float | None:
    return None if text in (None, "") else float(text)


def _typed_fields(row: dict) -> dict:
    """The typed fields of a row that has them."""
    return {"origin": Origin(row["origin"]), "start": _optional(row.get("start")),
            "start_cost": _optional(row.get("start_cost")),
            "attempts": int(row.get("attempts") or 1), "restarts": int(row.get("restarts") or 0),
            "relax_round": int(row.get("relax_round") or 0)}


def _legacy_fields(source: str) -> dict:
    """The typed fields read from the ``source`` words of a file without them.

    ``"seed"``, ``"up"``/``"down"`` (warm), ``"retry"``, ``"restart"``, ``"seed retry"``,
    ``"bisect"``, each perhaps followed by ``" (retry tried)"`` (two attempts) or
    ``" (restart tried)"`` (two, one cold); ``"polish<round> <speed>..."`` is a
    relaxation record of that round, ``start`` the speed its walk started from.
    """
    base, _, tried = source.partition(" (")
    polish = re.fullmatch(r"polish(\d+) (\S+)", base)
    if polish:
        return {"origin": Origin.RELAX, "relax_round": int(polish[1]),
                "start": float(polish[2])}
    if base not in _LEGACY:
        raise ParameterError("source", source, f"one of {sorted(_LEGACY)} or 'polish<n> <v>'")
    restarts = int(tried.startswith("restart tried"))
    return {"origin": _LEGACY[base], "attempts": 2 if tried else 1, "restarts": restarts}


def _binding(sol) -> list[str]:
    """Families that bind (optimal) or stay violated (infeasible), by margin."""
    if sol.status == "infeasible" and sol.violated:
        return [f for f in LIMIT_FAMILIES if f in sol.violated]
    tight = []
    for family, (margin, _) in sorted(sol.margins.items(), key=lambda kv: kv[1][0]):
        if family in LIMIT_FAMILIES and margin < 1e-4:
            tight.append(family)
    return tight


def _solve_point(gait, speed, guess, knots, robot, origin: Origin, solver, options=None,
                 relax_round: int = 0, starts: int = 1):
    """Solve one speed from ``guess`` (None: the built-in guess); ``(point, sol)``.

    ``starts`` > 1 (cold only): the best of the first ``starts`` built-in starts, asked
    of the solver as ``starts=``. The record names the start: ``guess``'s speed, and its
    cost if it is optimal.
    """
    t = time.perf_counter()
    kw = {} if options is None else {"options": options}
    if starts > 1:
        kw["starts"] = starts
    sol = solver(speed, gait, robot=robot, knots=knots, initial_guess=guess, **kw)
    start = None if guess is None else float(guess.speed)
    start_cost = float(guess.cost) if getattr(guess, "status", "") == "optimal" else None
    point = SweepPoint(speed=float(speed), status=sol.status, cost=float(sol.cost),
                       step_length=float(sol.step_length), ds_duration=float(sol.ds_duration),
                       limit_scale=float(sol.limit_scale), binding=_binding(sol), origin=origin,
                       seconds=time.perf_counter() - t, iterations=int(sol.stats["iterations"]),
                       start=start, start_cost=start_cost, relax_round=relax_round)
    return point, sol


def _rank(p: SweepPoint) -> tuple:
    """Preference among records of one speed (smaller first).

    Optimal (lower cost first), then infeasible (lower λ* first), then failed; on a tie
    the earlier relaxation round, then the lower start speed (cold first), so that the
    choice does not depend on the order in which parallel units appended their records.
    """
    if p.status == "optimal":
        key = (0, p.cost)
    elif p.status == "infeasible":
        key = (1, p.limit_scale if math.isfinite(p.limit_scale) else math.inf)
    else:
        key = (2, 0.0)
    return (*key, p.relax_round, -math.inf if p.start is None else p.start)


def _unique(points: list[SweepPoint]) -> list[SweepPoint]:
    """One record per speed: the best (see :func:`_rank`; the earlier one on a full tie)."""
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


class SweepStoreError(SolutionFileError):
    """A sweep CSV cannot be read as one: no header, another header, a damaged record.

    Attributes:
        path: the file.
        problem: what is wrong with it.
        fix: how to go on.
    """

    def __init__(self, path, problem: str, fix: str = "move it aside or pass another "
                 "out= (--out) file"):
        super().__init__(str(path), problem, fix)


@dataclass
class _CsvText:
    """A sweep CSV read whole: its header, its records (line number, row) and its tail.

    ``tail`` is a last line without its end of line: a record whose writer was killed
    while writing it (a record is written as one line, so only the last can be cut).
    """

    header: list[str]
    rows: list[tuple[int, dict]]
    tail: str

    @property
    def typed(self) -> bool:
        """Whether the header is :data:`HEADER` (else an older layout of its columns)."""
        return tuple(self.header) == HEADER


def _parse_csv(path: Path, text: str) -> _CsvText:
    """Split ``text``, the contents of ``path``, into header, rows and a partial tail.

    Raises:
        SweepStoreError: no header, another header, or a record with the wrong number
            of fields.
    """
    lines = text.split("\n")
    tail = lines.pop()  # ("" when the file ends with its end of line)
    if not lines:  # (one line without its end: a header, else no sweep CSV)
        lines, tail = [tail], ""
    header = next(csv.reader([lines[0]]))
    _check_header(path, header)
    rows = []
    for number, fields in enumerate(csv.reader(lines[1:]), start=2):
        if not fields:
            continue
        if len(fields) != len(header):
            raise SweepStoreError(path, f"line {number} has {len(fields)} fields where the "
                                  f"header has {len(header)} (a damaged record)",
                                  "delete that line (its speed is solved again on "
                                  "resuming) or pass another out= (--out) file")
        rows.append((number, dict(zip(header, fields, strict=True))))
    return _CsvText(header, rows, tail)


def _check_header(path: Path, header: list[str]) -> None:
    """Refuse a first line that is not a sweep CSV's header (:data:`HEADER` or older)."""
    if set(_REQUIRED) <= set(header) <= set(HEADER) and len(set(header)) == len(header):
        return
    if len(header) > 1 and _is_number(header[1]):
        problem = f"it has no header: its first line is a record ({','.join(header)[:60]})"
        fix = f"put the header back as its first line: {','.join(HEADER)}"
        raise SweepStoreError(path, problem, fix)
    raise SweepStoreError(path, f"its header ({','.join(header)[:80]}) is not a sweep CSV's "
                          f"({','.join(_REQUIRED[:4])},...)")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_csv(path: Path, text: str | None = None) -> _CsvText:
    """:func:`_parse_csv` of ``path`` (read now unless ``text``), a partial tail warned of."""
    parsed = _parse_csv(path, path.read_text() if text is None else text)
    if parsed.tail:
        warnings.warn(f"{path}: its last record is incomplete (its writer was killed while "
                      f"writing it) and is ignored: {parsed.tail[:60]!r}", RuntimeWarning,
                      stacklevel=3)
    return parsed


def _read_rows(path: Path) -> list[dict]:
    """The rows of a sweep CSV that hold a speed (see :func:`_read_csv`)."""
    return [r for _, r in _read_csv(path).rows if r.get("speed")]


def _points(path: Path, rows: list[tuple[int, dict]]) -> list[tuple[str, SweepPoint]]:
    """``(gait, point)`` of each row; a value that does not parse names its line.

    Raises:
        ParameterError: a ``source`` that names no :class:`Origin` (a file without the
            typed columns).
        SweepStoreError: another value that does not parse.
    """
    out = []
    for number, row in rows:
        try:
            out.append((row["gait"], SweepPoint.from_row(row)))
        except ParameterError:
            raise
        except (ValueError, TypeError) as err:
            raise SweepStoreError(path, f"line {number} does not parse ({err})",
                                  "correct or delete that line (its speed is solved again "
                                  "on resuming)") from err
    return out


def _csv_line(row: dict) -> str:
    """One record as a CSV line (its end of line included)."""
    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=list(HEADER)).writerow(row)
    return buf.getvalue()


@dataclass
class SweepResult:
    """All the points of a sweep of one gait, sorted by speed.

    Attributes:
        gait: gait name.
        knots: knot counts.
        points: the solved speeds.
        missing: speeds that were asked for but not solved (interrupted sweep).
        relaxation_rounds: the relaxation rounds the sweep ran (None: not relaxed, or
            unknown; read from a CSV, the last round that has records).
        relaxed_to_fixed_point: whether the relaxation ended because no speed could be
            improved from a neighbour (False: it stopped at its round limit; None:
            unknown).
        interrupted: the sweep was stopped (Ctrl-C) before it finished.
    """

    gait: str
    knots: dict | None
    points: list[SweepPoint] = field(default_factory=list)
    missing: list[float] = field(default_factory=list)
    relaxation_rounds: int | None = None
    relaxed_to_fixed_point: bool | None = None
    interrupted: bool = False

    def __post_init__(self):
        self.points = sorted(_unique(self.points), key=lambda p: p.speed)

    def __repr__(self) -> str:
        """The gait, its speeds by status, the feasible intervals and how it ended."""
        counts = ", ".join(f"{n} {status}" for status in ("optimal", "infeasible", "failed")
                           if (n := sum(p.status == status for p in self.points)))
        ranges = ", ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in self.feasible_intervals())
        ending = []
        if self.relaxation_rounds is not None:
            fixed = {True: " to its fixed point", False: " (round limit)"}.get(
                self.relaxed_to_fixed_point, "")
            ending.append(f"relaxed in {self.relaxation_rounds} rounds{fixed}")
        if self.missing:
            n = len(self.missing)
            ending.append(f"{n} speed{'' if n == 1 else 's'} missing")
        if self.interrupted:
            ending.append("interrupted")
        return (f"SweepResult({self.gait!r}, {len(self.points)} speeds: {counts or 'none'}; "
                f"feasible {ranges or 'nowhere'}" + "".join(f"; {e}" for e in ending) + ")")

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
        """Write all points (with a header) to ``path``, whole or not at all."""
        path = Path(path)
        text = _csv_line(dict(zip(HEADER, HEADER, strict=True))) + "".join(
            _csv_line({"gait": self.gait, **p.row()}) for p in self.points)
        write_atomically(path, lambda f: f.write(text.encode()))  # (never a partial file)
        return path

    def to_json(self, path) -> Path:
        """Write the result (points, intervals, binding ends) as JSON."""
        path = Path(path)
        path.write_text(json.dumps({
            "gait": self.gait, "knots": self.knots, "points": [p.row() for p in self.points],
            "missing": self.missing, "relaxation_rounds": self.relaxation_rounds,
            "relaxed_to_fixed_point": self.relaxed_to_fixed_point,
            "interrupted": self.interrupted, "feasible_intervals": self.feasible_intervals(),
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
                       [SweepPoint.from_row(r) for r in data["points"]], data.get("missing", []),
                       data.get("relaxation_rounds"), data.get("relaxed_to_fixed_point"),
                       data.get("interrupted", False))
        records = _points(path, [(n, r) for n, r in _read_csv(path).rows if r.get("speed")])
        gaits = sorted({g for g, _ in records})
        if gait is None and len(gaits) > 1:
            raise ParameterError("gait", None, f"one of {gaits} (the file holds several gaits)")
        name = gait or (gaits[0] if gaits else "")
        points = [p for g, p in records if g == name]
        rounds = max((p.relax_round for p in points if p.origin is Origin.RELAX), default=None)
        return cls(name, None, points, relaxation_rounds=rounds)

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
