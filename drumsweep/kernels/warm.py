"""Compiling the kernels on two cores at once.

From an empty cache numba compiles each kernel in the process that first calls it,
one after the other: most of a minute for the time loop (``driver.integrate``) and
what it calls. :func:`compile_split` shares that work with a second process: it
compiles the layer step (``muscl.muscl_update``, which holds the upwind step and the
pressure kernels) into the cache while this process compiles the moving interface
and the bed exchange, about as long; then the second process compiles the time loop
itself (which needs both halves: this process says when its half is in the cache)
while this one compiles the streak metrics, and this process loads the time loop
from the cache instead of compiling it. Each kernel is called once on a small state
with the argument types the time loop gives it, so the compiled signature is the one
the loop asks for (a kernel whose types differ is just compiled again by the loop).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from ..params import Params
from ..scenes import make_scene
from ..state import build_state
from .bed import apply_exchange, bed_image, hold_ends, plan_exchange
from .driver import integrate, move_interface
from .layer import upwind_fluxes, wave_speed
from .layout import W_DEP_SMALL
from .muscl import muscl_update
from .pressure import pressure_factor

#: how long to wait for the second process [s] before compiling without it
SIDE_TIMEOUT = 600.0


def _small_state(scene="core"):
    return build_state(Params(model="moving", n_x=16, n_theta=64), make_scene(scene))


def compile_side() -> None:
    """The second process's share: the layer step, then (once a line on stdin says the
    rest is in the cache) the time loop; stdin closed without that line means the first
    process has ended, and this one ends too. Its small state is on the ``pure`` scene (one
    bead size, no bed), whose construction compiles none of the first process's half."""
    st = _small_state("pure")
    muscl_update(st.U, st.W, st.coef, 1e-6, 4, True, True, st.W[W_DEP_SMALL], st.diag,
                 np.zeros(st.diag.shape[0]))
    if sys.stdin.readline():
        st.integrate(1)


def _compile_here() -> None:
    """This process's share: the rest of what the time loop calls."""
    st = _small_state()
    move_interface(st.U, st.W, st.coef, 0, st.bed.shape[1], st.RI, st.RF, st.iface)
    hold_ends(st.RI, st.RF)
    plan_exchange(st.bed, 0, st.RI, st.RF, st.CPL, st.cw, st.W, st.coef)
    apply_exchange(st.bed, 0, st.RI, st.RF, st.CPL, st.cw, st.W, st.coef, st.diag)
    upwind_fluxes(st.U, st.W, st.coef)
    wave_speed(st.U, st.W, st.coef)
    pressure_factor(st.W, st.coef, 1e-6)
    bed_image(st.bed, 0, st.RI, st.out_ring,
              np.zeros((1, len(st.out_ring), st.bed.shape[1]), np.float32)[0])


def cached() -> bool:
    """Whether the time loop has compiled code in the cache (numba internals: if they
    change, it counts as cached and nothing is split)."""
    index = getattr(getattr(getattr(integrate, "_cache", None), "_cache_file", None),
                    "_index_path", None)
    return not isinstance(index, str) or os.path.exists(index)


def side_command(**env: str) -> tuple[list[str], dict[str, str]]:
    """The second process's command line and environment (this one's, with ``env``). It
    imports this very copy of drumsweep: numba keys the cache by the source file's path,
    so another copy (an install beside a checkout) would not serve."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, **env, PYTHONPATH=os.pathsep.join(
        [root, *filter(None, [os.environ.get("PYTHONPATH")])]))
    return [sys.executable, "-c",
            "from drumsweep.kernels.warm import compile_side; compile_side()"], env


def compile_split(extra=None, watch=None) -> bool:
    """From an empty cache, compile the time loop's kernels in this process and a second
    one at once (module docstring), with ``extra()`` (more kernels to compile here, while
    the second process compiles the time loop) if given, then wait for the second
    process; a ``config.CompileWatch`` counts the wait as compiling. Returns whether it
    split; with the time loop cached already it does nothing."""
    if cached():
        return False
    argv, env = side_command()
    side = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env)
    try:
        _compile_here()
        try:
            side.stdin.write(b"cached\n")
            side.stdin.close()
        except OSError:  # it has ended: the time loop compiles here
            pass
        if extra is not None:
            extra()
        if watch is not None:
            watch.on_start(None)
        try:
            side.wait(SIDE_TIMEOUT)
        except subprocess.TimeoutExpired:  # the time loop compiles what is missing
            side.kill()
            side.wait()
        finally:
            if watch is not None:
                watch.on_end(None)
    except BaseException:
        side.kill()
        side.wait()
        raise
    return True
