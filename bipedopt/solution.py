"""`GaitSolution`: an optimized (or infeasible) periodic step and its dense samples."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bipedopt.exceptions import BipedOptError, ParameterError

STATUSES = ("optimal", "infeasible", "failed")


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
        margins: constraint family -> (smallest margin, where); > 0 satisfied.
        stats: iterations, build and solve seconds, solver stages.
        knots: knot counts {"ss": n, "ds": m}.
        x: the decision vector.
        distribution: ``"qp"`` or ``"paper"``.
        problem_options: the :class:`~bipedopt.ProblemOptions` of the NLP (as a dict),
            including the samples added by certification.
        robot: the :class:`bipedopt.Biped`.
        lam_x, lam_g: IPOPT's multipliers of the variable bounds and constraint rows at
            ``x`` (a warm start of the next speed uses them); None if not solved.
        companion: the λ* solve (problem, primal-dual result) in this process, from
            which the next speed's λ* is warm-started; not saved.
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
    knots: dict[str, int]
    x: np.ndarray
    distribution: str = "qp"
    problem_options: dict = field(default_factory=dict, repr=False)
    robot: object = field(default=None, repr=False)
    problem: object = field(default=None, repr=False, compare=False)
    report: object = field(default=None, repr=False, compare=False)
    lam_x: np.ndarray | None = field(default=None, repr=False, compare=False)
    lam_g: np.ndarray | None = field(default=None, repr=False, compare=False)
    companion: object = field(default=None, repr=False, compare=False)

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

    def _problem(self):
        if self.problem is None:
            from bipedopt.optimize.problem import ProblemOptions
            from bipedopt.optimize.solve import cached_problem

            opts = dict(self.problem_options)
            opts["extra_samples"] = tuple(tuple(p) for p in opts.get("extra_samples", ()))
            self.problem = cached_problem(self.robot, self.gait, self.knots, self.distribution,
                                          ProblemOptions(**opts))
            self.x = _insert_dependent(self.problem, np.asarray(self.x), self.speed)
        return self.problem

    def sample(self, n: int = 400) -> dict:
        """Re-evaluate the splines on about ``n`` samples (with wrenches and torques).

        Returns:
            dict with keys ``t, q, v, a, tau, phase, foot_wrench`` as the attributes.
        """
        from bipedopt.optimize.evaluate import dense_samples

        return dense_samples(self._problem(), self.x, self.speed, n)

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
        """Save to a ``.npz`` file (arrays plus JSON metadata); see :func:`load_solution`."""
        path = Path(path)
        meta = {
            "format": "bipedopt.GaitSolution/1",
            "gait": self.gait, "speed": self.speed, "status": self.status,
            "message": self.message, "cost": self.cost, "step_length": self.step_length,
            "duration": self.duration, "ds_duration": self.ds_duration,
            "limit_scale": self.limit_scale, "violated": self.violated,
            "impulses": [{k: (v.tolist() if isinstance(v, np.ndarray) else v)
                          for k, v in imp.items()} for imp in self.impulses],
            "margins": self.margins, "stats": self.stats, "knots": self.knots,
            "distribution": self.distribution, "problem_options": self.problem_options,
            "robot": _robot_meta(self.robot),
        }
        arrays = {"t": self.t, "q": self.q, "v": self.v, "a": self.a, "tau": self.tau,
                  "phase": self.phase.astype(str), "x": self.x,
                  **({"lam_x": self.lam_x, "lam_g": self.lam_g} if self.lam_g is not None else {}),
                  **{f"foot_wrench_{s}": w for s, w in self.foot_wrench.items()}}
        with path.open("wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
        return path


def _robot_meta(robot) -> dict:
    if robot is None:
        return {}
    spec = robot.spec
    example = getattr(robot, "example", None)
    return {"name": robot.name, "urdf": robot.urdf, "example": example,
            "spec": {"left": spec.left.__dict__, "right": spec.right.__dict__,
                     "base": list(spec.base), "friction": spec.friction,
                     "power_limits": spec.power_limits, "torque_limits": spec.torque_limits,
                     "velocity_limits": spec.velocity_limits}}


def _robot_from_meta(meta: dict):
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


def _insert_dependent(problem, x: np.ndarray, v: float) -> np.ndarray:
    """``x`` in ``problem``'s layout, from a file saved before the closed chain was lifted.

    Such a vector is the same without the ``.dependent`` blocks: they are inserted with
    their definitions. Any other size is returned unchanged (and does not fit).
    """
    dependent = [b for b in problem.blocks if b.name.endswith(".dependent")]
    if not dependent or x.size != problem.nx - sum(b.size for b in dependent):
        return x
    keep = np.ones(problem.nx, dtype=bool)
    for b in dependent:
        keep[b.slice] = False
    out = np.zeros(problem.nx)
    out[keep] = x
    full = problem.complete(out, v)
    for b in dependent:
        out[b.slice] = full[b.slice]
    return out


def load_solution(path: str | Path) -> GaitSolution:
    """Load a :class:`GaitSolution` saved by :meth:`GaitSolution.save`.

    Raises:
        ParameterError: the file does not exist or is not a saved solution.
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError("path", str(path), "an existing file saved by GaitSolution.save")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in data.files if k != "meta"}
    except (OSError, ValueError, KeyError) as err:
        raise ParameterError("path", str(path), "a .npz file saved by GaitSolution.save",
                             f"({err})") from err
    if meta.get("format") != "bipedopt.GaitSolution/1":
        raise BipedOptError(f"{path} is not a bipedopt solution file")
    wrench = {k[len("foot_wrench_"):]: v for k, v in arrays.items()
              if k.startswith("foot_wrench_")}
    impulses = [{k: (np.array(v) if isinstance(v, list) else v) for k, v in imp.items()}
                for imp in meta["impulses"]]
    margins = {k: (float(v[0]), str(v[1])) for k, v in meta["margins"].items()}
    problem_options = dict(meta.get("problem_options", {}))
    if "extra_samples" in problem_options:  # JSON has no tuples
        problem_options["extra_samples"] = tuple(tuple(p) for p in problem_options["extra_samples"])
    return GaitSolution(
        gait=meta["gait"], speed=meta["speed"], status=meta["status"], message=meta["message"],
        cost=meta["cost"], step_length=meta["step_length"], duration=meta["duration"],
        ds_duration=meta["ds_duration"], limit_scale=meta["limit_scale"],
        violated=list(meta["violated"]), t=arrays["t"], q=arrays["q"], v=arrays["v"],
        a=arrays["a"], tau=arrays["tau"], phase=arrays["phase"], foot_wrench=wrench,
        impulses=impulses, margins=margins, stats=meta["stats"], knots=meta["knots"],
        x=arrays["x"], distribution=meta["distribution"],
        problem_options=problem_options, robot=_robot_from_meta(meta["robot"]),
        lam_x=arrays.get("lam_x"), lam_g=arrays.get("lam_g"))
