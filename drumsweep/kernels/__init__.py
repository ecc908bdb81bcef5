"""Compiled (numba) kernels over flat arrays: closure, layer step, bed, time loop.

Nothing here knows about ``Params`` or xarray. The arrays the kernels share are
packed as ``layout`` says; ``drumsweep.state`` builds them and
``drumsweep.output`` labels what comes back.
"""
