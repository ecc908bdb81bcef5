"""Batch clusters through dask-jobqueue (drumsweep.orchestrator.hpc, ``drumsweep sweep
--cluster``): the job scripts hold the requested resources and the worker command, nothing
is submitted by --print-job-script, the cluster reaches the sweep, is scaled to --jobs and
closed at the end, and bad input gets one line. No batch system is needed: a sweep runs on
a stand-in cluster class, a LocalCluster on 127.0.0.1."""

import logging
import os
import stat
import sys
from typing import ClassVar

import dask
import pytest
import xarray as xr
from sweep_helpers import main

from drumsweep.orchestrator import hpc

try:
    import dask_jobqueue
except ImportError:
    dask_jobqueue = None

needs_jobqueue = pytest.mark.skipif(dask_jobqueue is None,
                                    reason="dask-jobqueue not installed (pip install '.[hpc]')")

TOML = """\
name = "hpc"
scene = "core"
revolutions = 0.25
record_every_rev = 0.0625

[params]
n_x = 32
n_theta = 128

[axes]
omega_rpm = [0.75, 1.5]
fill = [0.4, 0.6]
"""

RESOURCES = {"cores": 4, "memory": "8GiB", "walltime": "02:30:00", "queue": "short",
             "account": "proj42", "job_extra": ["--qos=normal"],
             "prologue": ["module load python/3.11"]}


@pytest.fixture
def no_submit(monkeypatch, tmp_path):
    """Fake sbatch/qsub/qdel/scancel on PATH that leave a mark, and dask-jobqueue's command
    runner made to fail: a test using this sees whether anything was submitted."""
    marks = tmp_path / "marks"
    bindir = tmp_path / "bin"
    bindir.mkdir()
    for name in ("sbatch", "scancel", "qsub", "qdel", "bsub", "bkill"):
        path = bindir / name
        path.write_text(f"#!/bin/sh\necho {name} >> {marks}\necho 'Submitted batch job 1'\n")
        path.chmod(path.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{bindir}{os.pathsep}{os.environ['PATH']}")
    calls = []
    if dask_jobqueue is not None:
        async def refuse(cmd, *args, **kwargs):
            calls.append(cmd)
            raise RuntimeError(f"test: {cmd} must not run")

        monkeypatch.setattr(dask_jobqueue.core.Job, "_call", staticmethod(refuse))
    yield lambda: (marks.read_text().split() if marks.exists() else []) + calls


@pytest.fixture
def clean_config():
    """The shipped jobqueue defaults only (cores and memory unset), whatever ~/.config says."""
    with dask.config.set({f"jobqueue.{k}.{key}": None for k in hpc.KINDS
                          for key in ("cores", "memory", "queue", "account", "walltime",
                                      "processes", "interface")}):
        yield


def _worker_line(script):
    lines = [ln for ln in script.splitlines() if "distributed.cli.dask_worker" in ln]
    assert len(lines) == 1, script
    return lines[0].split()


def _flags(script):
    """The worker command's options that take a value: ``{"--nthreads": "1", ...}``."""
    words = _worker_line(script)
    return {w: words[i + 1] for i, w in enumerate(words[:-1])
            if w.startswith("--") and not words[i + 1].startswith("--")}


# ------------------------------------------------------------------ job scripts
@needs_jobqueue
def test_slurm_script_holds_resources_and_worker_command(clean_config, no_submit):
    opts = hpc.cluster_options("slurm", **RESOURCES)
    script = hpc.job_script("slurm", **opts)
    header = [ln for ln in script.splitlines() if ln.startswith("#SBATCH")]
    for line in ("#SBATCH -p short", "#SBATCH -A proj42", "#SBATCH --cpus-per-task=4",
                 "#SBATCH --mem=8G", "#SBATCH -t 02:30:00", "#SBATCH --qos=normal"):
        assert line in header, script
    assert "module load python/3.11" in script.splitlines()
    assert script.index("module load") < script.index("dask_worker")
    words = _worker_line(script)
    assert words[:3] == [sys.executable, "-m", "distributed.cli.dask_worker"]
    assert words[3].startswith("tcp://")  # the scheduler in this process
    flags = _flags(script)
    assert flags["--nthreads"] == "1" and flags["--nworkers"] == "4"
    assert dask.utils.parse_bytes(flags["--memory-limit"]) == 2 * 2**30  # 8 GiB over 4 workers
    assert no_submit() == []


@needs_jobqueue
def test_job_scripts_give_workers_the_lean_dask_settings_the_user_did_not_make(
        clean_config, no_submit, monkeypatch):
    """As the local cluster's workers: no statistical profiler, slow watchdog and monitor,
    exported after the user's prologue; a setting of the user's own is not overridden."""
    from drumsweep.orchestrator.cluster import LEAN_DASK

    exports = {"DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
               "DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": LEAN_DASK["distributed.admin.tick.interval"],
               "DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL":
                   LEAN_DASK["distributed.admin.system-monitor.interval"]}
    for name in exports:
        monkeypatch.delenv(name, raising=False)
    lines = hpc.job_script("slurm", **hpc.cluster_options("slurm", **RESOURCES)).splitlines()
    for name, value in exports.items():
        assert f"export {name}={value}" in lines
        assert lines.index(f"export {name}={value}") > lines.index("module load python/3.11")
    monkeypatch.setenv("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED", "True")
    script = hpc.job_script("slurm", **hpc.cluster_options("slurm", **RESOURCES))
    assert "PROFILE__ENABLED" not in script
    assert "export DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=" in script
    assert no_submit() == []


@needs_jobqueue
def test_pbs_script_holds_resources_and_worker_command(clean_config, no_submit):
    opts = hpc.cluster_options("pbs", **dict(RESOURCES, job_extra=["-l place=scatter"]))
    script = hpc.job_script("pbs", **opts)
    header = [ln for ln in script.splitlines() if ln.startswith("#PBS")]
    for line in ("#PBS -q short", "#PBS -A proj42", "#PBS -l select=1:ncpus=4:mem=8192MB",
                 "#PBS -l walltime=02:30:00", "#PBS -l place=scatter"):
        assert line in header, script
    assert "module load python/3.11" in script.splitlines()
    flags = _flags(script)
    assert flags["--nthreads"] == "1" and flags["--nworkers"] == "4"
    assert no_submit() == []


@needs_jobqueue
def test_unset_options_come_from_dask_config(no_submit):
    config = {"jobqueue.slurm.cores": 3, "jobqueue.slurm.memory": "6GiB",
              "jobqueue.slurm.queue": "from-config", "jobqueue.slurm.walltime": "04:00:00",
              "jobqueue.slurm.processes": 1}  # drumsweep overrides processes: one per core
    with dask.config.set(config):
        opts = hpc.cluster_options("slurm", walltime="00:10:00")
        assert opts["cores"] == 3 and opts["processes"] == 3 and opts["memory"] == "6GiB"
        script = hpc.job_script("slurm", **opts)
    assert "#SBATCH --cpus-per-task=3" in script and "#SBATCH -p from-config" in script
    assert "#SBATCH -t 00:10:00" in script and "04:00:00" not in script  # given beats config
    flags = _flags(script)
    assert flags["--nthreads"] == "1" and flags["--nworkers"] == "3"


@needs_jobqueue
def test_account_is_the_project_on_sge_and_lsf(clean_config):
    assert hpc.cluster_options("sge", cores=1, memory="1GB", account="p1")["project"] == "p1"
    opts = hpc.cluster_options("lsf", cores=2, memory="2GB", account="p2",
                               options={"local-directory": "/scratch/x", "nanny": False})
    assert opts["project"] == "p2" and opts["local_directory"] == "/scratch/x"
    assert opts["nanny"] is False and "account" not in opts


@needs_jobqueue
def test_cli_prints_job_script_and_submits_nothing(clean_config, no_submit, tmp_path, capsys,
                                                   monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    code = main(["sweep", "--cluster", "slurm", "--jobs", "4", "--cores", "2", "--memory",
                 "4GiB", "--walltime", "01:00:00", "--queue", "debug", "--account", "acct",
                 "--job-extra=--constraint=haswell", "--job-prologue", "source env/bin/activate",
                 "--cluster-option", "local_directory=/tmp/w", "--print-job-script"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert out.startswith("#!/usr/bin/env bash\n")
    for line in ("#SBATCH -p debug", "#SBATCH -A acct", "#SBATCH --cpus-per-task=2",
                 "#SBATCH --mem=4G", "#SBATCH -t 01:00:00", "#SBATCH --constraint=haswell",
                 "source env/bin/activate"):
        assert line in out.splitlines()
    flags = _flags(out)
    assert flags["--nthreads"] == "1" and flags["--nworkers"] == "2"
    assert flags["--local-directory"] == "/tmp/w"
    assert "--jobs 4 would submit this script 4 times" in err and "nothing was submitted" in err
    assert no_submit() == []
    assert os.listdir(work) == []  # no output, no journal


# ------------------------------------------------------------- the sweep path
class StandIn:
    """A dask-jobqueue cluster class stand-in: a LocalCluster on 127.0.0.1 whose
    ``scale(jobs=N)`` starts N x processes single-threaded worker processes."""

    made: ClassVar[list] = []

    class job_cls:  # noqa: N801 (as dask-jobqueue names it): the command that submits a job
        submit_command = "true"

    def __new__(cls, **kwargs):
        from distributed import LocalCluster

        class Cluster(LocalCluster):
            def __init__(self, **kw):
                self.kwargs, self.scaled, self.closed = kw, [], 0
                super().__init__(n_workers=0, threads_per_worker=1, processes=True,
                                 host="127.0.0.1", dashboard_address=None,
                                 silence_logs=logging.ERROR)

            def scale(self, n=None, jobs=0, **kw):
                if n is None:
                    self.scaled.append(jobs)
                    n = jobs * self.kwargs["processes"]
                return super().scale(n)

            def close(self, *args, **kw):
                self.closed += 1
                return super().close(*args, **kw)

        cluster = Cluster(**kwargs)
        StandIn.made.append(cluster)
        return cluster


@pytest.fixture
def stand_in(monkeypatch):
    StandIn.made = []
    monkeypatch.setattr(hpc, "cluster_class", lambda kind: StandIn)
    monkeypatch.setattr(hpc, "_keywords", lambda cls: {"cores", "memory", "walltime", "queue",
                                                       "account", "local_directory"})
    return StandIn.made


@pytest.mark.slow
@needs_jobqueue
def test_cli_sweep_runs_on_the_cluster_scaled_to_jobs_and_closes_it(clean_config, stand_in,
                                                                     tmp_path, capsys):
    spec = tmp_path / "hpc.toml"
    spec.write_text(TOML)
    out = tmp_path / "hpc.nc"
    code = main(["sweep", str(spec), "-o", str(out), "--cluster", "slurm", "--jobs", "2",
                 "--cores", "1", "--memory", "1GB", "--walltime", "00:20:00", "--quiet"])
    assert code == 0, capsys.readouterr().err
    (cluster,) = stand_in
    assert cluster.scaled == [2] and cluster.closed >= 1
    assert cluster.kwargs == {"cores": 1, "processes": 1, "memory": "1GB",
                              "walltime": "00:20:00", "job_script_prologue": hpc.lean_exports()}
    with xr.open_dataset(out) as ds:
        assert ds.sizes["run"] == 4 and (ds["status"].values == "ok").all()
        assert ds.attrs["session_runs"] == 4


@needs_jobqueue
def test_cluster_closed_on_ctrl_c(clean_config, stand_in, tmp_path, capsys, monkeypatch):
    from drumsweep.orchestrator import driver

    spec = tmp_path / "hpc.toml"
    spec.write_text(TOML)
    seen = []

    def interrupted(spec, out, start_cluster=None, **kw):
        with start_cluster() as client:
            seen.append((client, kw["max_worker_losses"]))
            raise driver.SweepInterrupted("interrupted: no run had finished")

    monkeypatch.setattr(driver, "sweep", interrupted)
    code = main(["sweep", str(spec), "-o", str(tmp_path / "x.nc"), "--cluster", "pbs",
                 "--jobs", "2", "--cores", "1", "--memory", "1GB", "--quiet"])
    assert code == 130
    assert "interrupted" in capsys.readouterr().err
    (cluster,) = stand_in
    assert cluster.scaled == [2] and cluster.closed >= 1
    (client, losses), = seen
    assert client.cluster is cluster and client.status == "closed"
    assert losses == 2  # both workers gone: the sweep stops instead of waiting for none


@needs_jobqueue
def test_no_job_is_submitted_for_a_refused_output(clean_config, stand_in, no_submit, tmp_path,
                                                  capsys):
    spec = tmp_path / "hpc.toml"
    spec.write_text(TOML)
    out = tmp_path / "x.nc"
    out.write_bytes(b"not a sweep file")
    code = main(["sweep", str(spec), "-o", str(out), "--cluster", "slurm", "--jobs", "2",
                 "--cores", "1", "--memory", "1GB", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "x.nc" in err and err.strip().count("\n") == 0, err
    assert stand_in == [] and no_submit() == []
    assert out.read_bytes() == b"not a sweep file"


# ------------------------------------------------------------------- bad input
def test_missing_extra_is_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "dask_jobqueue", None)  # import fails as if not installed
    code = main(["sweep", "--cluster", "slurm", "--cores", "1", "--memory", "1GB",
                 "--print-job-script"])
    err = capsys.readouterr().err
    assert code == 2
    assert err == ("drumsweep: error: a batch cluster needs dask-jobqueue, which is not "
                   "installed: pip install 'drumsweep[hpc]'\n")
    with pytest.raises(ImportError, match=r"drumsweep\[hpc\]"):
        hpc.cluster_options("pbs", cores=1, memory="1GB")


@pytest.mark.parametrize("argv, message", [
    (["--cluster", "slurm", "--jobs", "0"], "argument --jobs: 0 is invalid: allowed an integer >= 1"),
    (["--cluster", "slurm", "--workers", "2"], "argument --workers: not allowed with argument --cluster"),
    (["--scheduler", "tcp://127.0.0.1:1", "--cluster", "pbs"], "argument --cluster: not allowed with argument --scheduler"),
    (["--cluster", "torque"], "argument --cluster: invalid choice: 'torque'"),
    (["--jobs", "4", "--cores", "2"],
     "--jobs, --cores, --print-job-script need --cluster {slurm,pbs,sge,lsf}"),
    (["--cluster", "slurm", "--memory", "lots"], "argument --memory: 'lots' is invalid: allowed a size"),
    (["--cluster", "slurm", "--walltime", "2h"], "argument --walltime: '2h' is invalid: allowed a time"),
    (["--cluster", "slurm", "--cluster-option", "novalue"], "argument --cluster-option: 'novalue' is invalid: allowed KEY=VALUE"),
])
def test_bad_cluster_arguments(argv, message, capsys):
    code = main(["sweep", *argv, "--print-job-script"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"drumsweep: error: {message}") and err.count("\n") == 1


@needs_jobqueue
@pytest.mark.parametrize("argv, message", [
    ([], "cores is not set: give it (--cores) or set jobqueue.slurm.cores"),
    (["--cores", "2"], "memory is not set: give it (--memory) or set jobqueue.slurm.memory"),
    (["--cores", "2", "--memory", "1GB", "--cluster-option", "bogus=1"],
     "--cluster-option bogus=1 is invalid: SLURMCluster has no keyword 'bogus'"),
    (["--cores", "2", "--memory", "1GB", "--cluster-option", "processes=4"],
     "--cluster-option processes=4 is not allowed: drumsweep runs one single-threaded"),
    (["--cores", "2", "--memory", "1GB", "--cluster-option", "cores=3"],
     "cores is given twice"),
    (["--cores", "2", "--memory", "1GB", "--queue", "two words"],
     "--queue 'two words' is invalid: allowed a name without spaces"),
])
def test_bad_cluster_options(argv, message, clean_config, no_submit, capsys):
    code = main(["sweep", "--cluster", "slurm", *argv, "--print-job-script"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"drumsweep: error: {message}") and err.count("\n") == 1
    assert no_submit() == []


@needs_jobqueue
def test_python_api_checks(clean_config):
    with pytest.raises(ValueError, match=r"^cluster='torque' is invalid: allowed slurm, pbs"):
        hpc.cluster_options("torque", cores=1, memory="1GB")
    with pytest.raises(ValueError, match=r"^cores=0 is invalid: allowed an integer >= 1"):
        hpc.cluster_options("slurm", cores=0, memory="1GB")
    opts = hpc.cluster_options("slurm", cores=1, memory="1GB")
    with pytest.raises(ValueError, match=r"^jobs=0 is invalid: allowed an integer >= 1"), \
            hpc.cluster_client("slurm", 0, **opts):
        pass
    with pytest.raises(ValueError, match=r"^job_extra=.* is invalid: allowed a list"):
        hpc.cluster_options("slurm", cores=1, memory="1GB", job_extra="--qos=x")


# ------------------------------------------------------- a batch system that is not there
def _fake_bin(tmp_path, monkeypatch, sbatch=None):
    """A PATH whose only batch commands are ``sbatch`` (a shell body, or none at all) and a
    ``scancel`` that does nothing."""
    bindir = tmp_path / "fakebin"
    bindir.mkdir()
    for name, body in (("sbatch", sbatch), ("scancel", "exit 0")):
        if body is not None:
            path = bindir / name
            path.write_text(f"#!/bin/sh\n{body}\n")
            path.chmod(path.stat().st_mode | stat.S_IEXEC)
    keep = [d for d in os.environ["PATH"].split(os.pathsep)
            if d and not os.path.exists(os.path.join(d, "sbatch"))]
    monkeypatch.setenv("PATH", os.pathsep.join([str(bindir), *keep]))


@needs_jobqueue
@pytest.mark.parametrize("sbatch,words", [
    (None, "'sbatch' is not on this machine's PATH"),
    ("echo 'sbatch: error: Batch job submission failed: Invalid account' >&2; exit 1",
     "sbatch refused the job: sbatch: error: Batch job submission failed: Invalid account"),
])
def test_a_batch_system_that_refuses_is_one_line_and_leaves_nothing(
        sbatch, words, clean_config, tmp_path, monkeypatch, capsys):
    import time

    _fake_bin(tmp_path, monkeypatch, sbatch)
    spec = tmp_path / "S.toml"
    spec.write_text(TOML)
    t0 = time.monotonic()
    code = main(["sweep", str(spec), "-o", str(tmp_path / "S.nc"), "--cluster", "slurm",
                 "--cores", "1", "--memory", "1GB", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and words in err, err
    assert "Traceback" not in err and time.monotonic() - t0 < 30
    assert sorted(os.listdir(tmp_path)) == ["S.toml", "fakebin"]


@needs_jobqueue
def test_jobs_that_never_leave_the_queue_stop_the_sweep_after_the_queue_timeout(
        clean_config, tmp_path, monkeypatch, capsys):
    _fake_bin(tmp_path, monkeypatch, "echo 'Submitted batch job 4242'")
    spec = tmp_path / "S.toml"
    spec.write_text(TOML)
    code = main(["sweep", str(spec), "-o", str(tmp_path / "S.nc"), "--cluster", "slurm",
                 "--cores", "1", "--memory", "1GB", "--quiet", "--queue-timeout", "3"])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1, err
    assert "no worker connected within 3 s" in err and "--queue-timeout" in err
    assert sorted(os.listdir(tmp_path)) == ["S.toml", "fakebin"]
