"""Shared fixtures. Models are vendored (urdf/) or generated, so tests run offline."""

import os

import numpy as np
import pytest

from bipedopt.robot.biped import Biped


@pytest.fixture(scope="session")
def hydroid() -> Biped:
    """The planar Hydroid of Table I / Table IV (shared: do not mutate)."""
    return Biped.hydroid()


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh generator with a fixed seed for each test."""
    return np.random.default_rng(20211)


# Solves in the tests run on CasADi's virtual machine: no kernel is compiled in the
# background while the suite runs (tests/test_compiled.py turns compiling on for its
# own cache). Subprocesses (the CLI and example tests) inherit this.
os.environ.setdefault("BIPEDOPT_COMPILE", "0")
