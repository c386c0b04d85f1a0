"""The rear-toe impulse analysis behind the non-strict (30) (DESIGN.md, docs/results.md)."""

import numpy as np
import pytest

from bipedopt.analysis import rear_toe_impulse_ratios


@pytest.mark.parametrize("gait", ["flat-foot", "heel-toe"])
def test_rear_toe_impulse_is_never_inside_the_friction_cone(hydroid, gait):
    ratios = rear_toe_impulse_ratios(hydroid, gait, n=300, seed=7)
    assert ratios.size >= 50  # enough landings with a positive normal impulse
    assert ratios.min() > hydroid.friction  # |i_x / i_z| > mu: (30) only admits i = 0
    # the impulse points along the toe-ankle line: slope (L_f - l_f) / H_f = 2
    expected = hydroid.foot.toe / hydroid.foot.height
    assert np.median(ratios) == pytest.approx(expected, rel=0.1)
