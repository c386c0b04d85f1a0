"""NLP-only bounds of the parametrization: closed-chain reach and phase durations."""

from __future__ import annotations

from bipedopt.constraints.base import ConstraintFamily
from bipedopt.gait.parametrization import REACH_LIMIT


class Reach(ConstraintFamily):
    """The inverse kinematics of a closed-chain leg stays away from full extension.

    Only the NLP has these rows: a motion that certification evaluates has its legs'
    angles from the same inverse kinematics, and the closure check finds any leg that
    could not reach its foothold.
    """

    name = "reach"
    equation = "§4.2"

    def sample_rows(self, nlp, s):
        """Each closed-chain leg's reach at one NLP sample."""
        self.rows(nlp, s.kin, s.theta, s.d, s.label)

    def rows(self, nlp, kin, theta, d, label: str) -> None:
        """Each closed-chain leg's hip-ankle distance below REACH_LIMIT of its length.

        The 2-link IK of :mod:`bipedopt.gait.parametrization` is defined (and its
        derivatives bounded) only there.
        """
        nlp.add(self.name, label, REACH_LIMIT - kin.reach(theta, d))


class Duration(ConstraintFamily):
    """Phase durations above their lower bounds (``options.min_ss_duration``).

    Only the NLP has these rows: they keep the splines' time scaling away from zero.
    """

    name = "duration"
    equation = "eq. (9)"

    def rows(self, nlp, gait, durations) -> None:
        """T_SS >= ``options.min_ss_duration`` (T_DS is bounded as a variable)."""
        for phase, Ti in zip(gait.phases, durations, strict=True):
            if phase.key == "ss":
                nlp.add(self.name, "T_ss", Ti - nlp.options.min_ss_duration)
