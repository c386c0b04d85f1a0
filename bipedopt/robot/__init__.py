"""Robot models: the Hydroid (Table I / Table IV), the `Biped` wrapper, other robots.

- :class:`Biped`, :class:`BipedSpec`, :class:`LegSpec`, :class:`FootSpec`: a planar biped
  and the roles of its joints and frames (``Biped.hydroid()``, ``Biped.from_urdf(...)``).
- :func:`sagittal`: reduce a 3D robot's URDF to its sagittal plane
  (:class:`PlanarBase` says where the planar base goes).
- :func:`load_example`: ready bipeds from other robots (``"talos"``).
"""

from bipedopt.robot.biped import Biped, BipedSpec, FootGeometry, FootSpec, LegSpec
from bipedopt.robot.examples import load_example
from bipedopt.robot.hydroid import HydroidParameters, JointLimits, hydroid_urdf
from bipedopt.robot.sagittal import PlanarBase, SagittalModel, model_to_urdf, sagittal

__all__ = [
    "Biped",
    "BipedSpec",
    "FootGeometry",
    "FootSpec",
    "HydroidParameters",
    "JointLimits",
    "LegSpec",
    "PlanarBase",
    "SagittalModel",
    "hydroid_urdf",
    "load_example",
    "model_to_urdf",
    "sagittal",
]
