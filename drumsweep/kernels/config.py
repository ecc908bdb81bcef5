"""numba options for every compiled kernel, kept in one place.

``cache=True`` writes compiled code next to the sources so later processes
(and dask workers) load it instead of compiling; ``nogil=True`` lets threads
run kernels side by side. ``fastmath`` stays off: results must be bitwise
reproducible across workers and runs. ``error_model="numpy"`` makes a division
by zero give inf/nan (caught by the driver's checks) instead of raising, which
also lets numba vectorise divisions.
"""

from numba import njit

JIT_OPTIONS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


def jit(func):
    """Compile ``func`` with the project's numba options."""
    return njit(**JIT_OPTIONS)(func)
