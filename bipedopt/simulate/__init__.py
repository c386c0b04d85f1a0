"""Forward simulation of a gait: rigid contacts with events, a ProxSuite QP controller.

:func:`simulate` walks a :class:`~bipedopt.GaitSolution` under the tracking QP
(:mod:`bipedopt.simulate.controller`) or open loop, in the contact dynamics of
:mod:`bipedopt.simulate.contact`, with the disturbances of
:mod:`bipedopt.simulate.disturbances`; it returns a :class:`Simulation`.
"""

from bipedopt.simulate.disturbances import GroundStep, MassScale, Push, SensorNoise
from bipedopt.simulate.simulation import FALL_RULES, Event, Simulation, load_simulation, simulate

__all__ = ["FALL_RULES", "Event", "GroundStep", "MassScale", "Push", "SensorNoise",
           "Simulation", "load_simulation", "simulate"]
