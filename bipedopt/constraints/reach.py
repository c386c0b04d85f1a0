"""NLP-only bounds of the parametrization: closed-chain reach and phase durations."""

from __future__ import annotations

from bipedopt.constraints.base import ConstraintFamily


class Reach(ConstraintFamily):
    """The inverse kinematics of a closed-chain leg stays away from full extension.

    Only the NLP has these rows: a motion that certification evaluates has its legs'
    angles from the same inverse kinematics, and the closure check finds any leg that
    could not reach its foothold.
    """

    name = "reach"
    equation = "§4.2"


class Duration(ConstraintFamily):
    """Phase durations above their lower bounds (``options.min_ss_duration``).

    Only the NLP has these rows: they keep the splines' time scaling away from zero.
    """

    name = "duration"
    equation = "eq. (9)"
