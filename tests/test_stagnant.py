"""The one stagnancy criterion (hopperfem.post.stagnant) and its two callers."""

import numpy as np
import pytest

from hopperfem.post import stagnant


def test_stagnant_criterion_and_reference_broadcast():
    speed = np.array([0.0, 0.009, 0.011, 1.0])
    np.testing.assert_array_equal(stagnant(speed, 1.0, 0.01), [True, True, False, False])
    # per-point reference (flow_pattern: the axis speed of each level)
    np.testing.assert_array_equal(stagnant([0.05, 0.05], [1.0, 0.4], 0.1), [True, False])


@pytest.mark.parametrize("fraction", [0.0, 1.0, -0.1])
def test_stagnant_fraction_out_of_range(fraction):
    with pytest.raises(ValueError, match="fraction"):
        stagnant([1.0], 1.0, fraction)
