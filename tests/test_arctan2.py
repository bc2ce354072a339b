"""The written-out atan2 of the hinge kernel (fenicsx_drape.physics.yarn_bending.arctan2)
against libm's (numpy.arctan2): every quadrant, the axes, tiny and huge ratios."""

import math

import numba
import numpy as np

from fenicsx_drape.physics.yarn_bending import arctan2


@numba.njit(cache=False)
def arctan2_all(y, x, out):
    for i in range(y.size):
        out[i] = arctan2(y[i], x[i])


def test_arctan2_within_3_ulp_of_libm():
    rng = np.random.default_rng(7)
    n = 200_000
    for scale in (1e-12, 1e-3, 1.0, 1e4):
        y = scale * rng.standard_normal(n)
        x = rng.standard_normal(n)
        out = np.empty(n)
        arctan2_all(y, x, out)
        ref = np.arctan2(y, x)
        ulp = np.abs(out - ref) / np.spacing(np.abs(ref))
        assert ulp.max() <= 3.0, (scale, ulp.max())


def test_arctan2_axes_and_branch_points():
    y = np.array([0.0, 1.0, -1.0, 0.0, 2.0, -2.0, 1.0, 1.0, math.tan(3 * math.pi / 8)])
    x = np.array([0.0, 0.0, 0.0, -1.0, 2.0, 2.0, -1.0, 1.0 / 0.66, 1.0])
    out = np.empty(y.size)
    arctan2_all(y, x, out)
    ref = np.arctan2(y, x)
    assert out[0] == 0.0
    assert np.allclose(out, ref, rtol=4e-16, atol=0.0)
