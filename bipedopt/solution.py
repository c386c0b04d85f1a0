"""`GaitSolution`: an optimized (or infeasible) periodic step and its dense samples."""

from __future__ import annotations

import dataclasses
import json
import os
import uuid
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bipedopt.exceptions import BipedOptError, ParameterError, SolutionFileError
from bipedopt.gait.catalog import get_gait
from bipedopt.gait.motion import GaitMotion, PhaseSamples
from bipedopt.gait.transcription import Knots, ProblemOptions
from bipedopt.optimize.starts import StartSpec

STATUSES = ("optimal", "infeasible", "failed")
FORMAT = "bipedopt.GaitSolution/2"
"""The file format :meth:`GaitSolution.save` writes (``/1`` files carry no motion)."""


@dataclass(frozen=True)
class ScalePoint:
    """A converged λ* solve on a solution's own NLP: its primal-dual point.

    Saved with the solution, so that the λ* solve of a neighbouring speed starts warm
    from it in any later process (the NLP is rebuilt from the solution's options).

    Attributes:
        x: the decision vector at s = λ*.
        lam_x, lam_g: its multipliers of the variable bounds and constraint rows.
        scale: λ*.
    """

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    scale: float


@dataclass
class WarmStart:
    """Solver state from which a later solve can start.

    Attributes:
        lam_x, lam_g: IPOPT's multipliers of the variable bounds and constraint rows at
            the solution's ``x`` (saved with the solution).
        problem: the NLP ``x`` belongs to (this process only; not saved).
        companion: the λ* solve (problem, primal-dual result) from which the next
            speed's λ* is warm-started (this process only; not saved).
        scale_point: the companion's point when its problem is the solution's own
            (saved with the solution; None if there is none).
    """

    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    problem: object = field(default=None, repr=False)
    companion: object = field(default=None, repr=False)
    scale_point: ScalePoint | None = field(default=None, repr=False)


@dataclass(frozen=True)
class LocalOptimum:
    """One distinct end point of a multi-start solve (``optimize_gait(starts=...)``).

    Two starts reach the same end point when their statuses agree and their costs and
    step lengths agree within :data:`bipedopt.optimize.strategy.SAME_OPTIMUM` (relative).

    Attributes:
        start: the start whose solve the record keeps: of the starts that reached it,
            the one with the lowest cost (or λ*), the earliest of equals.
        found_by: the names of every start that reached it, in the order of the starts.
        status: ``"optimal"``, ``"infeasible"`` (a local minimum of λ* above 1) or
            ``"failed"`` (where that solve stopped).
        cost: criterion (8) [N^2.m.s].
        step_length: d [m].
        ds_duration: T_DS [s].
        limit_scale: λ* (NaN if not computed).
        iterations: IPOPT iterations of ``start``'s solve.
        seconds: wall time of ``start``'s solve [s].
    """

    start: StartSpec
    found_by: tuple[str, ...]
    status: str
    cost: float
    step_length: float
    ds_duration: float
    limit_scale: float
    iterations: int
    seconds: float

    def to_json(self) -> dict:
        """This record as JSON-ready values (the start as its name and knobs)."""
        return {"start": {"name": self.start.name, **self.start.knobs()},
                "found_by": list(self.found_by), "status": self.status, "cost": self.cost,
                "step_length": self.step_length, "ds_duration": self.ds_duration,
                "limit_scale": self.limit_scale, "iterations": self.iterations,
                "seconds": self.seconds}

    @classmethod
    def from_json(cls, data: dict) -> LocalOptimum:
        """The record :meth:`to_json` wrote."""
        return cls(**{**data, "start": StartSpec(**data["start"]),
                      "found_by": tuple(data["found_by"])})


@dataclass
class GaitSolution:
    """One periodic step of a gait at a walking speed.

    Time origin t = 0 is just after the landing impact of the ``left`` foot, which is
    the stance foot in single support; the ``right`` foot lands at t = T.

    Attributes:
        gait: gait name (``"flat-foot"`` or ``"heel-toe"``).
        speed: walking speed v, the hip's mean forward speed [m/s].
        status: ``"optimal"`` (solved and certified by :func:`bipedopt.verify`),
            ``"infeasible"`` (no gait within the limits: see ``limit_scale`` and
            ``violated``) or ``"failed"`` (the solver or the certification failed).
        message: solver status and details.
        cost: criterion (8), (1/d) ∫ Γ^T Γ dt [N^2.m.s].
        step_length: d, the distance advanced per step [m].
        duration: T = d / v [s].
        ds_duration: T_DS [s].
        limit_scale: λ*, the smallest uniform scale of the torque, velocity and power
            limits at which this speed is feasible (<= 1: feasible); NaN if not computed.
        violated: constraint families that stay violated under the printed limits.
        t: sample times (N,) [s]; phase boundaries appear twice (before/after).
        q, v, a: Pinocchio coordinates, velocities, accelerations (N x 9).
        tau: joint torques (N x 6) [N.m], columns in ``robot.actuated_joint_names`` order.
        phase: phase label of each sample (N,).
        foot_wrench: side -> (N x 3) force x, force z [N], moment about y [N.m] at the
            ``<side>_sole`` frame, world axes; zero off the ground.
        impulses: per impact: ``{"time", "label", side: (ix, iz, m_y) at the sole}``.
        margins: constraint family -> (smallest margin, where) at the NLP's rows;
            >= 0 satisfied.
        stats: iterations, build and solve seconds, solver stages.
        knots: knot counts per phase kind.
        x: the decision vector.
        problem_options: the :class:`~bipedopt.ProblemOptions` of the NLP, including the
            samples added by certification.
        robot: the :class:`bipedopt.Biped`.
        motion: the step's splines (:class:`~bipedopt.gait.motion.GaitMotion`), what
            certification and playback evaluate; None for a file of format ``/1``.
        nlp_samples: per phase, the torques and wrenches the NLP claims at its samples
            (:class:`~bipedopt.gait.motion.PhaseSamples`), checked by certification.
        report: the certification (:class:`~bipedopt.VerificationReport`), if run.
        warm: solver state for warm starts (:class:`WarmStart`), None if not solved.
        optima: of a multi-start solve (``optimize_gait(starts=...)``), every distinct
            end point its starts reached (:class:`LocalOptimum`), the best first; empty
            for a single start.
        limit_scale_samples: λ* at the NLP's samples alone; ``limit_scale`` differs from it
            when certification of the gait at s = λ* added samples (an infeasible speed
            whose gait at that λ* violates the scaled limits between the samples).
    """

    gait: str
    speed: float
    status: str
    message: str
    cost: float
    step_length: float
    duration: float
    ds_duration: float
    limit_scale: float
    violated: list[str]
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    phase: np.ndarray
    foot_wrench: dict[str, np.ndarray]
    impulses: list[dict]
    margins: dict[str, tuple[float, str]]
    stats: dict
    knots: Knots
    x: np.ndarray
    problem_options: ProblemOptions = field(default_factory=ProblemOptions, repr=False)
    robot: object = field(default=None, repr=False)
    motion: GaitMotion | None = field(default=None, repr=False, compare=False)
    nlp_samples: tuple[PhaseSamples, ...] = field(default=(), repr=False, compare=False)
    report: object = field(default=None, repr=False, compare=False)
    warm: WarmStart | None = field(default=None, repr=False, compare=False)
    optima: tuple[LocalOptimum, ...] = field(default=(), repr=False, compare=False)
    limit_scale_samples: float = float("nan")

    @property
    def distribution(self) -> str:
        """The NLP's double-support wrench model, ``"qp"`` or ``"paper"``."""
        return self.problem_options.distribution

    @property
    def lam_x(self) -> np.ndarray | None:
        """IPOPT's multipliers of the variable bounds at ``x`` (None if not solved)."""
        return None if self.warm is None else self.warm.lam_x

    @property
    def lam_g(self) -> np.ndarray | None:
        """IPOPT's multipliers of the constraint rows at ``x`` (None if not solved)."""
        return None if self.warm is None else self.warm.lam_g

    @property
    def companion(self):
        """The λ* solve (problem, result) of this process, or None."""
        return None if self.warm is None else self.warm.companion

    @property
    def ok(self) -> bool:
        """True when ``status == "optimal"``."""
        return self.status == "optimal"

    @property
    def ss_duration(self) -> float:
        """T_SS = T - T_DS [s]."""
        return self.duration - self.ds_duration

    def __repr__(self) -> str:
        return (f"GaitSolution({self.gait!r}, v={self.speed:.3f} m/s, {self.status}, "
                f"cost={self.cost:.1f}, d={self.step_length:.3f} m, "
                f"T_DS={self.ds_duration:.3f} s, limit_scale={self.limit_scale:.3f})")

    def sample(self, n: int = 400) -> dict:
        """Re-evaluate the motion on about ``n`` samples (with wrenches and torques).

        Returns:
            dict with keys ``t, q, v, a, tau, phase, foot_wrench`` as the attributes.
        """
        return self._motion().samples(n, self.distribution)

    def _motion(self) -> GaitMotion:
        if self.motion is None:
            raise SolutionFileError("this solution", f"format {FORMAT[:-1]}1 without motion",
                                    "re-solve it (optimize_gait) and save it again")
        return self.motion

    # -- seeing it (bipedopt.viz) ---------------------------------------------------------

    def play(self, steps: int = 4, rate: float = 1.0, **kwargs):
        """Play ``steps`` steps in meshcat on localhost; see :func:`bipedopt.viz.play`."""
        from bipedopt.viz import play

        return play(self, steps, rate, **kwargs)

    def to_html(self, path: str | Path, steps: int = 4, **kwargs) -> Path:
        """Write a self-contained animation page; see :func:`bipedopt.viz.to_html`."""
        from bipedopt.viz import to_html

        return to_html(self, path, steps, **kwargs)

    def plot_stick(self, count: int = 12, ax=None):
        """Stick diagram of the step (Figs. 9/10); see :func:`bipedopt.viz.plot_stick`."""
        from bipedopt.viz import plot_stick

        return plot_stick(self, count, ax)

    def plot_feet(self, ax=None):
        """Foot angles qf1, qf2 (Figs. 11/13); see :func:`bipedopt.viz.plot_feet`."""
        from bipedopt.viz import plot_feet

        return plot_feet(self, ax)

    def plot_torques(self, fig=None):
        """Torques with Table IV limits (Figs. 12/14); see :func:`bipedopt.viz.plot_torques`."""
        from bipedopt.viz import plot_torques

        return plot_torques(self, fig)

    def plot_reactions(self, fig=None):
        """Ground reactions, friction, CoP; see :func:`bipedopt.viz.plot_reactions`."""
        from bipedopt.viz import plot_reactions

        return plot_reactions(self, fig)

    # -- persistence --------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Save to a ``.npz`` file (arrays plus JSON metadata); see :func:`load_solution`.

        The file is written whole or not at all (:func:`write_atomically`): a file already
        at ``path`` is replaced only once the new one is complete on disk.

        Raises:
            SolutionFileError: the file cannot be written (full disk, no such folder,
                ``path`` a folder, no permission); nothing is left of the new file.
        """
        path = Path(path)
        meta = {
            "format": FORMAT,
            "gait": self.gait, "speed": self.speed, "status": self.status,
            "message": self.message, "cost": self.cost, "step_length": self.step_length,
            "duration": self.duration, "ds_duration": self.ds_duration,
            "limit_scale": self.limit_scale, "limit_scale_samples": self.limit_scale_samples,
            "violated": self.violated,
            "impulses": [{k: (v.tolist() if isinstance(v, np.ndarray) else v)
                          for k, v in imp.items()} for imp in self.impulses],
            "margins": self.margins, "stats": self.stats,
            "knots": {"ss": self.knots.ss, "ds": self.knots.ds},
            "distribution": self.distribution,
            "problem_options": dataclasses.asdict(self.problem_options),
            "nlp_sample_keys": [s.key for s in self.nlp_samples],
            "robot": _robot_meta(self.robot),
            "optima": [o.to_json() for o in self.optima],
        }
        arrays = {"t": self.t, "q": self.q, "v": self.v, "a": self.a, "tau": self.tau,
                  "phase": self.phase.astype(str), "x": self.x,
                  **({"lam_x": self.lam_x, "lam_g": self.lam_g} if self.lam_g is not None else {}),
                  **_scale_point_arrays(self.warm),
                  **{f"foot_wrench_{s}": w for s, w in self.foot_wrench.items()},
                  **(self.motion.arrays() if self.motion is not None else {}),
                  **{k: v for i, s in enumerate(self.nlp_samples) for k, v in s.arrays(i).items()}}
        write_atomically(path, lambda f: np.savez_compressed(
            f, meta=np.array(json.dumps(meta)), **arrays))
        return path


def _scale_point_arrays(warm: WarmStart | None) -> dict[str, np.ndarray]:
    """The arrays a saved file keeps of a :class:`ScalePoint` (none without one)."""
    point = None if warm is None else warm.scale_point
    if point is None:
        return {}
    return {"scale_x": point.x, "scale_lam_x": point.lam_x, "scale_lam_g": point.lam_g,
            "scale_value": np.array(point.scale)}


def _scale_point_from(arrays: dict) -> ScalePoint | None:
    """The :class:`ScalePoint` of a file's arrays, if it has one."""
    if "scale_lam_g" not in arrays:
        return None
    return ScalePoint(arrays["scale_x"], arrays["scale_lam_x"], arrays["scale_lam_g"],
                      float(arrays["scale_value"]))


def write_atomically(path: Path, write) -> None:
    """Write a file through ``write(binary file)`` whole or not at all.

    ``write`` fills a temporary file in ``path``'s folder, which is flushed to disk
    (``fsync``) and renamed to ``path`` (atomic on POSIX): a reader sees the old file or the
    new one, never a part, and a fault (full disk, interruption) leaves the old file as it
    was and no temporary file behind.

    Raises:
        SolutionFileError: the file cannot be written (the operating system's reason).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with tmp.open("wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:
        raise SolutionFileError(str(path), f"cannot be written ({err.strerror or err}); "
                                "nothing was written and any file there is unchanged",
                                "free some space or choose a writable file path") from err
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass  # (the folder itself is unusable: nothing was created in it)
    _sync_folder(path.parent)


def _sync_folder(folder: Path) -> None:
    """Flush the folder's entry of a renamed file to disk (where the platform allows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # (some file systems do not sync folders; the rename itself is done)
    finally:
        os.close(fd)


def _robot_meta(robot) -> dict:
    if robot is None:
        return {}
    spec = robot.spec
    example = getattr(robot, "example", None)
    return {"name": robot.name, "urdf": robot.urdf, "example": example,
            "inertias": robot.inertia_table(),
            "spec": {"left": spec.left.__dict__, "right": spec.right.__dict__,
                     "base": list(spec.base), "friction": spec.friction,
                     "power_limits": spec.power_limits, "torque_limits": spec.torque_limits,
                     "velocity_limits": spec.velocity_limits}}


def _robot_from_meta(meta: dict):
    """The robot of a file's metadata: its URDF (or example name) and spec, then inertias.

    The inertias are the model's when it was saved: they can differ from its URDF's.
    """
    robot = _robot_from_urdf_meta(meta)
    if meta and meta.get("inertias") is not None:
        robot.set_inertias(meta["inertias"])
    return robot


def _robot_from_urdf_meta(meta: dict):
    from bipedopt.robot.biped import Biped, BipedSpec, LegSpec

    if not meta or not meta.get("urdf"):
        return Biped.hydroid()
    if meta.get("example"):  # mesh paths of the saving machine: rebuild from the package
        from bipedopt.robot.examples import load_example

        return load_example(meta["example"])
    s = meta["spec"]
    spec = BipedSpec(left=LegSpec(**s["left"]), right=LegSpec(**s["right"]),
                     base=tuple(s["base"]), friction=s["friction"],
                     power_limits=s["power_limits"], torque_limits=s["torque_limits"],
                     velocity_limits=s["velocity_limits"])
    return Biped.from_urdf_string(meta["urdf"], spec, name=meta["name"])


def problem_options_from(meta: dict) -> ProblemOptions:
    """The :class:`ProblemOptions` saved in a file's metadata (JSON has no tuples)."""
    opts = dict(meta.get("problem_options", {}))
    opts["extra_samples"] = tuple(tuple(p) for p in opts.get("extra_samples", ()))
    if opts.get("scaled_limits") is not None:
        opts["scaled_limits"] = tuple(opts["scaled_limits"])
    if "distribution" in meta:
        opts.setdefault("distribution", meta["distribution"])
    return ProblemOptions(**opts)


FIX = "use a file saved by GaitSolution.save or `bipedopt optimize --out` (save it again)"
"""How to get a usable solution file (the fix of every :class:`SolutionFileError` of a load)."""
META_KEYS = ("gait", "speed", "status", "message", "cost", "step_length", "duration",
             "ds_duration", "limit_scale", "violated", "impulses", "margins", "stats",
             "knots", "robot")
"""The metadata every solution file holds."""
SAMPLE_ARRAYS = ("t", "q", "v", "a", "tau", "phase", "foot_wrench_left", "foot_wrench_right")
"""The dense samples every solution file holds, one row per sample."""


def load_solution(path: str | Path) -> GaitSolution:
    """Load a :class:`GaitSolution` saved by :meth:`GaitSolution.save`.

    Raises:
        ParameterError: there is no such file.
        SolutionFileError: the file is not a complete solution file: not a readable
            ``.npz`` archive (truncated, empty, another kind of file), another format, or
            some metadata or array missing or inconsistent.
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError("path", str(path), "an existing file saved by GaitSolution.save")
    meta, arrays = _read_archive(path)
    _check_contents(path, meta, arrays)
    try:
        return _solution_from(meta, arrays)
    except SolutionFileError as err:
        raise SolutionFileError(str(path), f"{err.path}: {err.problem}", err.fix) from err
    except (BipedOptError, KeyError, IndexError, TypeError, ValueError, AttributeError) as err:
        raise SolutionFileError(str(path), f"its contents are inconsistent "
                                f"({type(err).__name__}: {_first_line(err)})", FIX) from err


def _first_line(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    return lines[0] if lines else repr(err)


def _read_archive(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The metadata and arrays of a ``.npz`` archive, every member read in full."""
    try:
        with np.load(path, allow_pickle=False) as data:
            files = list(data.files)
            arrays = {k: data[k] for k in files}
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error) as err:
        what = "is empty" if path.stat().st_size == 0 else "is not a readable .npz archive"
        raise SolutionFileError(str(path), f"{what} (truncated, damaged or another kind of "
                                f"file: {_first_line(err)})", FIX) from err
    if "meta" not in arrays:
        raise SolutionFileError(str(path), "is a .npz archive without bipedopt's metadata "
                                f"(its arrays: {', '.join(files[:8]) or 'none'})", FIX)
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except ValueError as err:
        raise SolutionFileError(str(path), f"its metadata is not valid JSON ({err})",
                                FIX) from err
    if not isinstance(meta, dict):
        raise SolutionFileError(str(path), "its metadata is not a bipedopt record", FIX)
    return meta, arrays


def _check_contents(path: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Refuse a file of another format, or one whose metadata or arrays are incomplete."""
    tag = meta.get("format")
    if tag not in (FORMAT, FORMAT[:-1] + "1"):
        raise SolutionFileError(str(path), f"has format {tag!r}, not a bipedopt solution "
                                f"({FORMAT} or {FORMAT[:-1]}1)", FIX)
    missing = [k for k in META_KEYS if k not in meta]
    required = [*SAMPLE_ARRAYS, "x"]
    if "motion_numbers" in arrays and "gait" in meta:
        required += [f"motion_params_{i}" for i in range(_phase_count(path, meta["gait"]))]
    required += [f"nlp_{i}_{name}" for i in range(len(meta.get("nlp_sample_keys", ())))
                 for name in PhaseSamples.FIELDS]
    missing += [f"array {k!r}" for k in required if k not in arrays]
    if missing:
        raise SolutionFileError(str(path), f"is incomplete: {', '.join(missing[:6])} "
                                f"missing{' ...' if len(missing) > 6 else ''}", FIX)
    rows = {k: arrays[k].shape[0] if arrays[k].ndim else 0 for k in SAMPLE_ARRAYS}
    if len(set(rows.values())) != 1:
        raise SolutionFileError(str(path), "its dense samples disagree in length ("
                                + ", ".join(f"{k} {n}" for k, n in rows.items()) + ")", FIX)


def _phase_count(path: Path, gait) -> int:
    try:
        return len(get_gait(gait).phases)
    except (BipedOptError, TypeError) as err:
        raise SolutionFileError(str(path), f"names a gait this bipedopt does not know "
                                f"({_first_line(err)})", FIX) from err


def _solution_from(meta: dict, arrays: dict[str, np.ndarray]) -> GaitSolution:
    """The :class:`GaitSolution` of a file's checked metadata and arrays."""
    wrench = {k[len("foot_wrench_"):]: v for k, v in arrays.items()
              if k.startswith("foot_wrench_")}
    impulses = [{k: (np.array(v) if isinstance(v, list) else v) for k, v in imp.items()}
                for imp in meta["impulses"]]
    margins = {k: (float(v[0]), str(v[1])) for k, v in meta["margins"].items()}
    robot = _robot_from_meta(meta["robot"])
    knots = Knots(**meta["knots"])
    motion = (GaitMotion.from_arrays(robot, get_gait(meta["gait"]), knots, arrays)
              if "motion_numbers" in arrays else None)
    samples = tuple(PhaseSamples.from_arrays(key, i, arrays)
                    for i, key in enumerate(meta.get("nlp_sample_keys", ())))
    point = _scale_point_from(arrays)  # (an infeasible gait has it, and no cost multipliers)
    warm = (WarmStart(arrays.get("lam_x"), arrays.get("lam_g"), scale_point=point)
            if "lam_g" in arrays or point is not None else None)
    return GaitSolution(
        gait=meta["gait"], speed=meta["speed"], status=meta["status"], message=meta["message"],
        cost=meta["cost"], step_length=meta["step_length"], duration=meta["duration"],
        ds_duration=meta["ds_duration"], limit_scale=meta["limit_scale"],
        violated=list(meta["violated"]), t=arrays["t"], q=arrays["q"], v=arrays["v"],
        a=arrays["a"], tau=arrays["tau"], phase=arrays["phase"], foot_wrench=wrench,
        impulses=impulses, margins=margins, stats=meta["stats"], knots=knots,
        x=arrays["x"], problem_options=problem_options_from(meta), robot=robot,
        motion=motion, nlp_samples=samples, warm=warm,
        optima=tuple(LocalOptimum.from_json(o) for o in meta.get("optima", ())),
        limit_scale_samples=meta.get("limit_scale_samples", meta["limit_scale"]))
