"""bipedopt: optimal periodic walking gaits of planar bipeds with feet.

Reproduces Hobon, De-León-Gómez, Abba, Aoustin, Chevallereau, *Feasible Speeds
for Two Optimal Periodic Walking Gaits of a Planar Biped Robot*, Robotica 2021.
"""

from importlib.metadata import PackageNotFoundError, version

from bipedopt.robot.biped import Biped, BipedSpec, LegSpec
from bipedopt.robot.hydroid import HydroidParameters

try:
    __version__ = version("bipedopt")
except PackageNotFoundError:  # imported from a source tree that was not installed
    __version__ = "0+unknown"

__all__ = ["Biped", "BipedSpec", "HydroidParameters", "LegSpec", "__version__"]
