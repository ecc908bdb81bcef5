"""Default static and moving ``core`` runs against their stored final state.

tests/data/golden_core.npz was written by tests/make_golden.py before the kernels'
interfaces were repacked; a change of code shape must leave every number alone.
"""

import numpy as np
import pytest

from make_golden import CASES, PATH, golden_arrays


@pytest.fixture(scope="module")
def golden():
    with np.load(PATH) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("model", list(CASES))
def test_default_core_run_matches_stored_state(golden, model):
    new = golden_arrays(model)
    stored = {k: v for k, v in golden.items() if k.startswith(model + "/")}
    assert sorted(new) == sorted(stored)
    for name, ref in stored.items():
        got = new[name]
        assert got.shape == ref.shape, name
        if ref.dtype == np.float32:  # the bed image: the same fractions, stored as float32
            np.testing.assert_array_equal(got, ref, err_msg=name)
        else:
            scale = max(float(np.nanmax(np.abs(ref))), 1e-300)
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * scale, err_msg=name)
