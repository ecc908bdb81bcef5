import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))  # tests/naive.py and tests/reference.py

from drumsweep import Params  # noqa: E402


@pytest.fixture(scope="session")
def small_params():
    """A coarse but physical configuration for quick tests."""
    return Params(n_x=64, n_theta=320)
