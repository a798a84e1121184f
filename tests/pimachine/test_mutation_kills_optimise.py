"""Known answer for `snap`: the nearest memory variable of the same dimension (issue 27)."""

import jax.numpy as jnp
import numpy as np

from jaxabs.pimachine._optimise import snap


def test_snap_picks_the_nearest_variable_of_the_same_dimension_by_squared_distance():
    # M = 3 memory variables over Tt = 3 steps (W = 1): m0 = 0, m1 = 1, m2 = 5 (dimension 2).
    mem = jnp.asarray(np.array([0.0, 1.0, 5.0])[:, None, None] * np.ones((3, 3, 1)))[None]
    mdim = jnp.array([1, 1, 2])
    vtemp = jnp.asarray(np.array([
        [0.9, 1.2, 0.8],    # d^2 to m0, m1 = 2.89, 0.09: m1
        [0.2, 0.2, 0.2],    # 0.12, 1.92: m0 (a signed sum of cubes would say m1: 0.024, -1.5)
        [4.9, 5.0, 5.1],    # nearest is m2, but it is of dimension 2: m1 (d^2 48.0 vs 75.0)
        [0.1, 0.0, -0.1],   # dimension 2: the only candidate is m2, however far
    ])[None, :, :, None])
    vdim = jnp.array([[1, 1, 1, 2]])
    np.testing.assert_array_equal(np.asarray(snap(vtemp, mem, mdim, vdim)), [[1, 0, 1, 2]])
