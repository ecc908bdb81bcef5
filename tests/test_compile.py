"""Knowing when numba compiles, and for how long (drumsweep.kernels.config.compile_watch)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
from numba import njit

from drumsweep.kernels.config import COMPILING_NOTICE, compile_watch


def test_compile_watch_times_compilation_and_announces_it_before_it_starts():
    seen = []
    with compile_watch(lambda: seen.append(w.count)) as w:

        @njit
        def add_one(x):
            return x + 1

        assert w.count == 0 and w.seconds == 0.0
        assert add_one(1) == 2
        assert seen == [0]  # called once, before the first compilation finished
        assert w.count == 1 and w.seconds > 0.0
        first = w.seconds
        add_one(2)  # compiled already: nothing to time
        assert w.count == 1 and w.seconds == first
        add_one(1.5)  # a new signature compiles again, without a second notice
        assert w.count == 2 and w.seconds > first and seen == [0]
    add_one(2j)  # outside the block: not counted
    assert w.count == 2


SCRIPT = textwrap.dedent("""
    import collections
    from numba.core import event
    import drumsweep
    from drumsweep.kernels.config import compile_watch, say_compiling

    compiled = collections.Counter()

    class Count(event.Listener):
        def on_start(self, ev):
            fn = ev.data["dispatcher"].py_func
            if fn.__module__.startswith("drumsweep"):
                compiled[fn.__qualname__] += 1

        def on_end(self, ev):
            pass

    with compile_watch(say_compiling) as w, event.install_listener("numba:compile", Count()):
        drumsweep.run(drumsweep.Params(model="moving", scheme="muscl4", layer_model="hydrostatic",
                                       n_x=32, n_theta=64), "core", 0.25, progress=False)
    print(w.count, w.seconds, ",".join(sorted(k for k, n in compiled.items() if n > 1)) or "-")
""")


@pytest.mark.slow
def test_an_empty_cache_compiles_once_and_a_full_one_loads(tmp_path):
    """... and each kernel once: a literal argument (``True``, a layout constant) gives
    numba a type of its own, so a kernel called with two literals compiled twice (about
    3 s for the pressure step's transfer)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    runs = [subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                           text=True, timeout=600, check=True) for _ in range(2)]
    (count1, seconds1, twice1), (count2, seconds2, _) = [r.stdout.split() for r in runs]
    assert int(count1) >= 1 and float(seconds1) > 1.0
    assert twice1 == "-"
    assert runs[0].stderr.count(COMPILING_NOTICE) == 1
    assert int(count2) == 0 and float(seconds2) == 0.0 and COMPILING_NOTICE not in runs[1].stderr


SPLIT = textwrap.dedent("""
    import collections
    from numba.core import event
    import drumsweep
    from drumsweep.kernels.warm import cached, compile_split

    compiled = collections.Counter()

    class Count(event.Listener):
        def on_start(self, ev):
            compiled[ev.data["dispatcher"].py_func.__qualname__] += 1

        def on_end(self, ev):
            pass

    with event.install_listener("numba:compile", Count()):
        before = cached()
        split = compile_split()
        drumsweep.run(drumsweep.Params(model="moving", scheme="muscl4", layer_model="hydrostatic",
                                       n_x=32, n_theta=64), "core", 0.25, progress=False)
    print(before, split, cached(), compiled["muscl_update"], compiled["move_interface"],
          compiled["integrate"], compiled["plan_exchange"])
""")


@pytest.mark.slow
def test_from_an_empty_cache_a_second_process_compiles_the_layer_step(tmp_path):
    """compile_split: the layer step and the time loop are compiled by the second process
    and loaded here (the argument types match a run's); the moving interface and the bed
    kernels were compiled once, here."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", SPLIT], env=env, capture_output=True, text=True,
                         timeout=900, check=True).stdout.split()
    assert out == ["False", "True", "True", "0", "1", "0", "1"]


def _literal_calls():
    """Per (kernel, argument position): what the kernels' own calls pass there, a literal's
    source text (``True``, ``3``, a layout constant) or None for anything else."""
    import ast
    import glob

    import drumsweep.kernels

    src = os.path.dirname(drumsweep.kernels.__file__)
    trees = [ast.parse(open(path).read()) for path in glob.glob(os.path.join(src, "*.py"))]

    def jitted(fn):
        return isinstance(fn, ast.FunctionDef) and any(
            getattr(d.func if isinstance(d, ast.Call) else d, "id", None) == "jit"
            for d in fn.decorator_list)

    kernels = {fn.name for tree in trees for fn in ast.walk(tree) if jitted(fn)}
    seen: dict[tuple[str, int], set] = {}
    for tree in trees:
        for fn in ast.walk(tree):
            if not jitted(fn):
                continue
            for call in ast.walk(fn):
                if isinstance(call, ast.Call) and isinstance(call.func, ast.Name) \
                        and call.func.id in kernels:
                    for k, arg in enumerate(call.args):
                        literal = (isinstance(arg, ast.Constant) and isinstance(arg.value, int)) \
                            or (isinstance(arg, ast.Name) and arg.id.isupper())
                        seen.setdefault((call.func.id, k), set()).add(
                            ast.unparse(arg) if literal else None)
    return seen


def test_no_kernel_is_called_with_two_different_literals():
    """A compiled kernel calling another with a literal bool, int or layout constant gives
    numba a type of its own for that argument: two different literals (or a literal and a
    variable) at one position compile the callee twice from an empty cache (the pressure
    step's transfer: about 3 s). The slow empty-cache test counts the compilations; this
    reads the calls."""
    seen = _literal_calls()
    assert ("muscl_update", 5) in seen  # the scan sees the kernels' calls
    twice = {f"{name} argument {k}: {sorted(map(str, v))}" for (name, k), v in seen.items()
             if len(v) > 1 and v != {None}}
    assert not twice


def test_the_second_compiling_process_ends_with_the_first(tmp_path):
    """A first process killed while it compiles closes the second one's stdin without the
    line that says its half is cached: the second ends after the layer step instead of
    compiling the time loop for nobody."""
    import glob

    from drumsweep.kernels import warm

    cache = tmp_path / "cache"
    argv, env = warm.side_command(NUMBA_CACHE_DIR=str(cache))
    side = subprocess.run(argv, stdin=subprocess.DEVNULL, env=env, capture_output=True,
                          timeout=600)
    assert side.returncode == 0, side.stderr.decode()[-2000:]
    index = {os.path.basename(p).split("-")[0] for p in glob.glob(f"{cache}/**/*.nbi",
                                                                   recursive=True)}
    assert "muscl.muscl_update" in index and "driver.integrate" not in index, sorted(index)
