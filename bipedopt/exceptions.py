"""Exceptions raised by bipedopt.

Every error a user can cause derives from :class:`BipedOptError`. Each subclass
carries structured fields (the offending name, value, bound, file) and a
message that says how to fix the problem. An infeasible walking speed is *not*
an exception: it is a result with a status (see ``GaitSolution.status``).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def near_matches(name: str, choices: Iterable[str], n: int = 3) -> list[str]:
    """Return up to ``n`` names of ``choices`` that look like ``name``."""
    choices = list(choices)
    close = difflib.get_close_matches(name, choices, n=n, cutoff=0.4)
    if not close:
        close = [c for c in choices if name.lower() in c.lower()][:n]
    return close


class BipedOptError(Exception):
    """Base class of every error raised by bipedopt.

    An error pickles with its message and fields, so that one raised in a worker process
    (a sweep's, or an executor's of ``optimize_gait(starts=k)``) reaches the caller as
    itself: unpickling rebuilds it without calling ``__init__``, whose arguments differ
    from the message that ``Exception`` keeps.
    """

    def __reduce__(self):
        return _rebuilt, (type(self), self.args, self.__dict__)


def _rebuilt(cls, args: tuple, fields: dict) -> BipedOptError:
    """The error of class ``cls`` with message ``args`` and attributes ``fields``."""
    err = cls.__new__(cls)
    Exception.__init__(err, *args)
    err.__dict__.update(fields)
    return err


class URDFError(BipedOptError):
    """A URDF file or string could not be read or parsed.

    Attributes:
        source: path of the file (or ``"<string>"``).
        reason: what the parser reported.
    """

    def __init__(self, source: str, reason: str):
        self.source = source
        self.reason = reason
        super().__init__(
            f"cannot load URDF {source!r}: {reason}. Check that the file exists and is "
            "valid URDF XML (e.g. `python -c \"import yourdfpy; yourdfpy.URDF.load(path)\"`)."
        )


class NameNotFoundError(BipedOptError):
    """A joint or frame name is not in the model.

    Attributes:
        kind: ``"joint"`` or ``"frame"``.
        name: the name that was asked for.
        suggestions: names of the model that look like it.
    """

    def __init__(self, kind: str, name: str, available: Iterable[str], hint: str = ""):
        self.kind = kind
        self.name = name
        available = list(available)
        self.suggestions = near_matches(name, available)
        listing = (
            f" Did you mean {', '.join(repr(s) for s in self.suggestions)}?"
            if self.suggestions
            else f" Available {kind}s: {', '.join(available[:12])}"
            + (" ..." if len(available) > 12 else "")
            + "."
        )
        super().__init__(f"{kind} {name!r} is not in the model.{listing}"
                         + (f" {hint}" if hint else ""))


class JointNotFoundError(NameNotFoundError):
    """A joint name is not in the model."""

    def __init__(self, name: str, available: Iterable[str], hint: str = ""):
        super().__init__("joint", name, available, hint)


class FrameNotFoundError(NameNotFoundError):
    """A frame name is not in the model."""

    def __init__(self, name: str, available: Iterable[str], hint: str = ""):
        super().__init__("frame", name, available, hint)


class DimensionError(BipedOptError):
    """An array does not have the expected shape.

    Attributes:
        what: name of the argument (``"q"``, ``"v"``, ...).
        expected: expected length or shape.
        got: the shape received.
    """

    def __init__(self, what: str, expected: int | tuple, got: tuple, hint: str = ""):
        self.what = what
        self.expected = expected
        self.got = got
        super().__init__(
            f"{what} has shape {got}, expected {expected}." + (f" {hint}" if hint else "")
        )


class ParameterError(BipedOptError, ValueError):
    """A numeric parameter is out of its valid range.

    Attributes:
        name: the parameter.
        value: the value received.
        requirement: what a valid value satisfies (e.g. ``"> 0"``).
    """

    def __init__(self, name: str, value: object, requirement: str, hint: str = ""):
        self.name = name
        self.value = value
        self.requirement = requirement
        super().__init__(
            f"{name} = {value!r} is invalid: it must be {requirement}."
            + (f" {hint}" if hint else "")
        )


class ChoiceError(BipedOptError, ValueError):
    """A name is not one of the valid choices (gait name, contact kind, mode...).

    Attributes:
        what: what was being chosen.
        value: the value received.
        choices: the valid choices.
    """

    def __init__(self, what: str, value: object, choices: Iterable[str]):
        self.what = what
        self.value = value
        self.choices = list(choices)
        close = near_matches(str(value), self.choices)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        super().__init__(
            f"unknown {what} {value!r}; valid choices: {', '.join(map(repr, self.choices))}.{hint}"
        )


class ModelStructureError(BipedOptError):
    """The robot model does not have the structure bipedopt needs.

    Raised for legs that are not planar hip-knee-ankle chains, unsupported
    joint types, zero-mass links that make the dynamics singular, missing
    limits.

    Attributes:
        item: the joint, link or leg concerned.
        reason: what is wrong.
    """

    def __init__(self, item: str, reason: str, hint: str = ""):
        self.item = item
        self.reason = reason
        super().__init__(f"{item}: {reason}." + (f" {hint}" if hint else ""))


class LegChainError(ModelStructureError):
    """A leg is not a planar 2-link chain hip -> knee -> ankle with a foot.

    Raised when the hip, knee and ankle joints are not a parent chain, a joint does
    not rotate about the world y axis, the legs are not straight down in the zero
    posture, or the foot frames are not attached to the ankle.

    Attributes:
        side: ``"left"``, ``"right"`` or ``"base"``.
        joint: the joint (or frame) concerned.
    """

    def __init__(self, side: str, joint: str, reason: str, hint: str = ""):
        self.side = side
        self.joint = joint
        super().__init__(f"{side} {joint}" if side else joint, reason, hint)


class MissingLimitError(ModelStructureError):
    """An actuated joint has no usable torque, velocity or power limit.

    Attributes:
        joint: the joint.
        kind: ``"torque"``, ``"velocity"`` or ``"power"``.
        value: what the model carries (0, inf, NaN) or None when absent.
    """

    def __init__(self, joint: str, kind: str, value: float | None, hint: str = ""):
        self.joint = joint
        self.kind = kind
        self.value = value
        got = "none given" if value is None else f"got {value}"
        super().__init__(joint, f"has no usable {kind} limit ({got})", hint)


class SingularMassMatrixError(ModelStructureError):
    """The joint-space mass matrix is not positive definite: some subtree has no inertia.

    Attributes:
        joint: the joint whose subtree is massless (or ``""`` when no single joint is
            to blame).
        links: the links of that subtree.
        min_eigenvalue: the smallest eigenvalue of the mass matrix found [kg or kg.m^2].
    """

    def __init__(self, joint: str, links: list[str], min_eigenvalue: float, hint: str = ""):
        self.joint = joint
        self.links = list(links)
        self.min_eigenvalue = min_eigenvalue
        if joint:
            reason = (f"its subtree (links {', '.join(self.links)}) has no mass or no inertia "
                      f"about the joint axis, so the mass matrix is singular "
                      f"(smallest eigenvalue {min_eigenvalue:.3g})")
        else:
            reason = f"the mass matrix is singular (smallest eigenvalue {min_eigenvalue:.3g})"
        super().__init__(joint or "model", reason, hint)


class SolutionFileError(BipedOptError):
    """A solution file cannot be read or written, or a saved solution used as it is.

    Attributes:
        path: the file (or what holds the solution).
        problem: what is wrong with it.
        fix: how to get a usable one.
    """

    def __init__(self, path: str, problem: str, fix: str):
        self.path = path
        self.problem = problem
        self.fix = fix
        super().__init__(f"{path}: {problem}; {fix}.")
