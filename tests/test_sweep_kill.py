"""SIGKILL of a sweep at every durable step of its commit protocol, then resume.

As SQLite tests recovery by failing at every write, a sweep is killed (the
``DRUMSWEEP_CRASH_AT="STEP:N"`` fault hook: SIGKILL the N-th time the parent
reaches STEP) at each step a finished batch passes: the parent received it
(``run_finished``), its entry is written under a temporary name
(``entry_written``), renamed into place (``entry_renamed``), the output is
consolidated to a temporary file (``merged``), it replaced the output
(``output_replaced``) and the journal is removed (``journal_removed``). Then
the same command resumes. What must hold whatever the storage design: the
resume exits 0, every run is present and bitwise the run of an uninterrupted
sweep (timings apart), no committed run runs again, and nothing but the output
is left next to it. The same when the resume itself is killed at each step.

The runs go to one external dask worker started once for the module, so each
sweep process costs its start-up only.
"""

import os
import re
import signal
import subprocess

import pytest
import xarray as xr
from sweep_helpers import ExternalCluster, command, data_vars_equal

N = 6
SPEC = """\
name = "crash"
scene = "core"
revolutions = 0.5
record_every_rev = 0.03125

[params]
n_x = 32
n_theta = 128

[axes]
omega_rpm = [0.75, 1.5]
fill = [0.35, 0.5, 0.6]
"""
STEPS = ("run_finished", "entry_written", "entry_renamed", "merged", "output_replaced",
         "journal_removed")
#: runs committed when the parent is killed at the N-th (1-based) reach of a per-batch step,
#: with one run per batch
COMMITTED = {"run_finished": lambda n: n - 1, "entry_written": lambda n: n - 1,
             "entry_renamed": lambda n: n}


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    folder = tmp_path_factory.mktemp("crash_cluster")
    with ExternalCluster(folder, workers=1) as address:
        yield address


@pytest.fixture(scope="module")
def reference(cluster, tmp_path_factory):
    folder = tmp_path_factory.mktemp("crash_reference")
    spec = folder / "crash.toml"
    spec.write_text(SPEC)
    out = folder / "crash.nc"
    result = _sweep(cluster, spec, out)
    assert result.returncode == 0, result.stderr
    with xr.open_dataset(out) as ds:
        assert (ds["status"].values == "ok").all()
        yield ds.load()


def _sweep(cluster, spec, out, crash=None):
    env = dict(os.environ)
    env.pop("DRUMSWEEP_CRASH_AT", None)
    if crash:
        env["DRUMSWEEP_CRASH_AT"] = crash
    return subprocess.run(command("sweep", spec, "-o", out, "--scheduler", cluster,
                                  "--batch-size", "1"),
                          capture_output=True, text=True, timeout=300, env=env, check=False)


def _done_before(stderr):
    """Runs the resume found done, from its first line about the output."""
    m = re.search(rf"(\d+) of {N} runs already done", stderr)
    if m:
        return int(m[1])
    return N if f"all {N} runs already done" in stderr else 0


def _killed(cluster, spec, out, crash):
    result = _sweep(cluster, spec, out, crash)
    assert result.returncode == -signal.SIGKILL, \
        f"{crash}: the sweep was not killed (exit {result.returncode}): {result.stderr}"


def _check_resume(cluster, spec, out, reference, committed=None):
    result = _sweep(cluster, spec, out)
    assert result.returncode == 0, result.stderr
    done = _done_before(result.stderr)
    if committed is not None:
        assert done == committed, result.stderr
    with xr.open_dataset(out) as ds:
        assert (ds["status"].values == "ok").all()
        assert data_vars_equal(reference, ds) == []
        if done < N:  # nothing committed ran again
            assert int(ds.attrs["session_runs"]) == N - done
    assert sorted(os.listdir(os.path.dirname(out))) == sorted([os.path.basename(spec),
                                                               os.path.basename(out)])
    return result


def _spec(tmp_path):
    spec = tmp_path / "crash.toml"
    spec.write_text(SPEC)
    return spec, tmp_path / "crash.nc"


QUICK = [("entry_renamed", N), ("merged", 1)]
CASES = [(s, n) for s in STEPS for n in ((1, N) if s in COMMITTED else (1,))]


def _marks(case, quick):
    return [] if case in quick else [pytest.mark.slow]


@pytest.mark.parametrize("step,n", [pytest.param(*c, marks=_marks(c, QUICK)) for c in CASES])
def test_killed_at_a_step_then_resumed(cluster, reference, tmp_path, step, n):
    spec, out = _spec(tmp_path)
    _killed(cluster, spec, out, f"{step}:{n}")
    committed = COMMITTED[step](n) if step in COMMITTED else None
    _check_resume(cluster, spec, out, reference, committed)


@pytest.mark.parametrize("step", [pytest.param(s, marks=_marks((s, None), {("entry_written", None)}))
                                  for s in STEPS])
def test_resume_killed_at_a_step_then_resumed(cluster, reference, tmp_path, step):
    spec, out = _spec(tmp_path)
    _killed(cluster, spec, out, "entry_renamed:3")
    _killed(cluster, spec, out, f"{step}:1")
    _check_resume(cluster, spec, out, reference)


def test_every_step_is_a_named_crash_point():
    from drumsweep.orchestrator import storage

    assert tuple(storage.CRASH_STEPS) == STEPS
