"""Hypothesis strategies shared by the fuzz tests."""

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

FLOATS = (np.float32, np.float64, np.float16)


def arrays(dtypes, max_dims=3, max_side=4, min_side=0):
    """Arrays of any of `dtypes` and shape; float elements include NaN and +-inf."""
    return dtypes.flatmap(lambda dt: hnp.arrays(
        dt, hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=min_side,
                             max_side=max_side),
        elements=None if dt not in FLOATS else st.floats(
            allow_nan=True, allow_infinity=True, width=16)))
