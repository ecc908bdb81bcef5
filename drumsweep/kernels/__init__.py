"""Compiled (numba) kernels over flat arrays: closure, layer step, bed, time loop.

Nothing here knows about ``Params`` or xarray; ``drumsweep.run`` prepares the
arrays and collects the output.
"""
