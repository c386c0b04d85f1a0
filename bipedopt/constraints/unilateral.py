"""Normal contact forces are non-negative, f_z >= 0."""

from __future__ import annotations

from bipedopt.constraints.base import ContactFamily


class Unilateral(ContactFamily):
    """Normal contact forces are non-negative, f_z >= 0."""

    name = "unilateral"
    equation = "eq. (29)"
