"""The centre of pressure of a flat foot inside its sole."""

from __future__ import annotations

from bipedopt.constraints.base import ContactFamily


class CoP(ContactFamily):
    """The centre of pressure of a flat foot inside its sole."""

    name = "cop"
    equation = "eq. (31)"
