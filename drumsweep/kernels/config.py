"""numba options for every compiled kernel, kept in one place.

``cache=True`` writes compiled code next to the sources so later processes
(and dask workers) load it instead of compiling; ``nogil=True`` lets threads
run kernels side by side. ``fastmath`` stays off: results must be bitwise
reproducible across workers and runs. ``error_model="numpy"`` makes a division
by zero give inf/nan (caught by the driver's checks) instead of raising, which
also lets numba vectorise divisions.

numba's cache only notices changes to the file a function is defined in, not
to the kernels it calls in other files (the driver would keep running a stale
copy of an edited layer step). ``_check_cache`` therefore keeps a hash of all
kernel sources beside the cache and drops the cached kernels when it differs.
It does so in the directory numba actually caches in (asked of the first
compiled kernel): ``drumsweep/kernels/__pycache__`` normally, the directory
under ``NUMBA_CACHE_DIR`` when that is set, or numba's per-user fallback for a
read-only install.

:func:`compile_watch` times numba's compilations (numba raises an event only
when it compiles, none when it loads a kernel from the cache), so a run can
say that it compiles before it does and report compile and run time apart.
"""

import glob
import hashlib
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from numba import njit
from numba.core import event

#: what :func:`say_compiling` prints (every kernel compiled in 11.5 s on one core of an
#: otherwise idle 2-core machine: tests/test_compile.py measures it from an empty cache)
COMPILING_NOTICE = ("drumsweep: compiling the numba kernels (once per installation; a line "
                    "every few seconds until done); later runs load them from the cache")
#: seconds between the lines that say compilation goes on (under 5: no silence of 5 s)
COMPILING_TICK = 4.0

JIT_OPTIONS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")

_HERE = os.path.dirname(os.path.abspath(__file__))


def _source_stamp() -> str:
    digest = hashlib.sha256()
    for path in sorted(glob.glob(os.path.join(_HERE, "*.py"))):
        with open(path, "rb") as fh:
            digest.update(fh.read())
    return digest.hexdigest()


_CHECKED: set[str] = set()


def _check_cache(cache: str) -> None:
    """Drop the cached kernels in ``cache`` unless they were built from these sources."""
    if cache in _CHECKED:
        return
    _CHECKED.add(cache)
    stamp = _source_stamp()
    stamp_file = os.path.join(cache, "drumsweep-kernels.sha256")
    try:
        with open(stamp_file) as fh:
            if fh.read().strip() == stamp:
                return
    except OSError:
        pass
    try:
        for path in glob.glob(os.path.join(cache, "*.nbi")) + glob.glob(os.path.join(cache, "*.nbc")):
            os.remove(path)
        os.makedirs(cache, exist_ok=True)
        tmp = f"{stamp_file}.{os.getpid()}"
        with open(tmp, "w") as fh:
            fh.write(stamp)
        os.replace(tmp, stamp_file)
    except OSError:  # not writable: numba then cannot cache there either
        pass


def jit(func=None, *, nrt=True):
    """Compile ``func`` with the project's numba options.

    ``@jit(nrt=False)`` compiles a kernel that allocates nothing without numba's
    reference counting: every row it takes of a 2-d array (``W[W_ETA]``) is then a
    plain view, not an atomic increment and decrement of the array's count (some
    15 ns each, which in the pressure step of the 200-cell layer added up to about a
    tenth of that step). Such a kernel cannot allocate (numba refuses to compile it)
    and must not return a view.
    """
    if func is None:
        return lambda f: jit(f, nrt=nrt)
    disp = njit(**JIT_OPTIONS, **({} if nrt else {"_nrt": False}))(func)
    # where numba keeps this kernel's cache (numba internals: if they change, fall back
    # to the directory beside the sources)
    cache = getattr(getattr(disp, "_cache", None), "_cache_path", None)
    _check_cache(cache if isinstance(cache, str) else os.path.join(_HERE, "__pycache__"))
    return disp


class CompileWatch(event.Listener):
    """Time numba spends compiling while installed (see :func:`compile_watch`).

    Listens to numba's ``"numba:compile"`` event, which numba raises only when
    it compiles (a kernel loaded from the cache raises none); a kernel that
    compiles the kernels it calls nests their events inside its own, and only
    the outermost ones are timed.

    Attributes
    ----------
    seconds : wall time spent compiling so far [s].
    count : outermost compilations so far.
    """

    def __init__(self, on_first: Callable[[], None] | None = None,
                 tick: Callable[[float, int], None] | None = None) -> None:
        self.seconds = 0.0
        self.count = 0
        self._depth = 0
        self._t0 = 0.0
        self._on_first = on_first
        self._tick = tick
        self._started = 0.0
        self._done = threading.Event()

    def on_start(self, event: event.Event) -> None:
        if self._depth == 0:
            if self.count == 0:
                self._started = time.perf_counter()
                if self._on_first is not None:
                    self._on_first()
                if self._tick is not None:
                    threading.Thread(target=self._ticking, daemon=True).start()
            self._t0 = time.perf_counter()
        self._depth += 1

    def _ticking(self) -> None:
        """Call ``tick(elapsed, kernels done)`` every :data:`COMPILING_TICK` s of compiling."""
        while not self._done.wait(COMPILING_TICK):
            if self._depth > 0:
                self._tick(time.perf_counter() - self._started, self.count)

    def stop(self) -> None:
        self._done.set()

    def on_end(self, event: event.Event) -> None:
        self._depth -= 1
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._t0
            self.count += 1


@contextmanager
def compile_watch(on_first: Callable[[], None] | None = None) -> Iterator[CompileWatch]:
    """Measure numba compilation inside the block: ``with compile_watch() as w: ...; w.seconds``.

    Parameters
    ----------
    on_first : called once, when the first compilation inside the block starts
        (before it runs), e.g. :func:`say_compiling`; then, while compiling goes on,
        :func:`say_still_compiling` every :data:`COMPILING_TICK` seconds.

    Notes
    -----
    numba compiles under one process-wide lock and its events are
    process-wide, so compilations that other threads start inside the block
    are counted too.
    """
    watch = CompileWatch(on_first, say_still_compiling if on_first is not None else None)
    try:
        with event.install_listener("numba:compile", watch):
            yield watch
    finally:
        watch.stop()


def say_compiling() -> None:
    """Print :data:`COMPILING_NOTICE` on stderr."""
    print(COMPILING_NOTICE, file=sys.stderr, flush=True)


def say_still_compiling(elapsed: float, done: int) -> None:
    print(f"drumsweep: compiling ({elapsed:.0f} s, {done} kernels done)", file=sys.stderr,
          flush=True)
