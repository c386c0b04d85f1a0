"""Contact forces inside the friction pyramid, |f_x| <= μ f_z."""

from __future__ import annotations

from bipedopt.constraints.base import ContactFamily


class Friction(ContactFamily):
    """Contact forces inside the friction pyramid, |f_x| <= μ f_z."""

    name = "friction"
    equation = "eq. (29)"
