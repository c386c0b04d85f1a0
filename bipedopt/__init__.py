"""bipedopt: optimal periodic walking gaits of planar bipeds with feet.

Reproduces Hobon, De-León-Gómez, Abba, Aoustin, Chevallereau, *Feasible Speeds
for Two Optimal Periodic Walking Gaits of a Planar Biped Robot*, Robotica 2021.
"""

from importlib.metadata import PackageNotFoundError, version

from bipedopt.optimize.problem import Knots, ProblemOptions, build_problem
from bipedopt.optimize.sizing import limit_scales, size_actuators
from bipedopt.optimize.solve import SolveOptions
from bipedopt.optimize.strategy import optimize_gait
from bipedopt.optimize.sweep import SweepResult, plot_sweeps, sweep_gaits, sweep_speeds
from bipedopt.robot.biped import Biped, BipedSpec, LegSpec
from bipedopt.robot.hydroid import HydroidParameters
from bipedopt.simulate import Simulation, load_simulation, simulate
from bipedopt.solution import GaitSolution, load_solution
from bipedopt.verify import VerificationReport, verify

try:
    __version__ = version("bipedopt")
except PackageNotFoundError:  # imported from a source tree that was not installed
    __version__ = "0+unknown"

__all__ = [
    "Biped", "BipedSpec", "GaitSolution", "HydroidParameters", "Knots", "LegSpec",
    "ProblemOptions", "SolveOptions", "VerificationReport", "__version__", "build_problem",
    "Simulation", "SweepResult", "load_simulation", "load_solution", "optimize_gait",
    "limit_scales", "plot_sweeps", "simulate", "size_actuators", "sweep_gaits", "sweep_speeds",
    "verify",
]
