"""The column-at-a-time helpers equal numpy's own reductions, NaN and inf included."""

from __future__ import annotations

import numpy as np
import pytest

from bt_companion.arrays import column_min, finite_rows_mask


@pytest.mark.parametrize("seed", range(5))
def test_finite_rows_mask_and_column_min_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(500, 4)).astype(np.float32 if seed % 2 else np.float64)
    bad = rng.integers(0, a.size, 40)
    a.flat[bad[:20]] = np.nan
    a.flat[bad[20:]] = rng.choice([np.inf, -np.inf], 20)
    for cols in (None, 1, 2, 3):
        ref = np.isfinite(a if cols is None else a[:, :cols]).all(axis=1)
        assert np.array_equal(finite_rows_mask(a, cols), ref)
    ints = rng.integers(-1000, 1000, (300, 3))
    assert np.array_equal(column_min(ints), ints.min(axis=0)) and column_min(ints).dtype == ints.dtype
    assert finite_rows_mask(np.zeros((0, 2))).shape == (0,)
