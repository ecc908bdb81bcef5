"""The sweep engine on real dask clusters: the documented dataset, equality with
``drumsweep.run``, independence of the worker count, failures, a killed worker,
resume and refusal of a foreign output."""

import json
import logging
import os
import re
import signal

import numpy as np
import pytest
import xarray as xr
from sweep_helpers import TIMINGS, as_stored, data_vars_equal, main, merge, records, tiny_spec

import drumsweep.output
from drumsweep import Params, run
from drumsweep.orchestrator import OutputError, load_spec, single_run, sweep
from drumsweep.orchestrator.schema import layout_of, stack
from drumsweep.orchestrator.worker import classify, run_values
from drumsweep.output import RUN_SCALARS, VARIABLES, RunOutput

FRACTION_STEPS = 32767

SPEC = tiny_spec(axes={"omega_rpm": [0.75, 1.5], "fill": [0.4, 0.55], "delta_m": [0.01, 0.02]})


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def baseline(client, tmp_path_factory):
    """The 8-run SPEC swept on the 2-worker cluster."""
    out = tmp_path_factory.mktemp("baseline") / "base.nc"
    sweep(SPEC, out, client=client, progress=False).close()
    return out


def test_documented_dataset(baseline):
    spec = load_spec(SPEC)
    with xr.open_dataset(baseline) as ds:
        assert dict(ds.sizes) == {"run": 8, "rev": 17, "xi": 32, "r": 16, "theta": 128}
        assert list(ds["run"].values) == list(range(8))
        for name in ("omega_rpm", "fill", "delta_m"):
            assert ds[name].dims == ("run",) and name in ds.coords
        assert [ds["fill"].values[i] for i in range(4)] == [0.4, 0.4, 0.55, 0.55]
        assert ds["x"].dims == ("run", "xi") and "x" in ds.coords
        # x = xi L depends on fill
        assert not np.array_equal(ds["x"].values[0], ds["x"].values[2])
        assert (ds["status"].values == "ok").all() and (ds["message"].values == "").all()
        assert ds["q_mid"].dims == ("run", "rev") and ds["delta"].dims == ("run", "xi")
        assert ds["bed"].dims == ("run", "r", "theta") and ds["bed"].dtype == np.float32
        # stored packed: int16 steps of 1/32767, CF's scale_factor and fill value
        enc = ds["bed"].encoding
        assert enc["dtype"] == np.int16 and enc["scale_factor"] == np.float32(1 / 32767)
        assert enc["_FillValue"] == -32767 and np.isnan(ds["bed"].values).any()
        # the finished file: many runs per chunk (all 8 fit), each chunk with its checksum
        assert ds["bed"].encoding["zlib"] and ds["bed"].encoding["chunksizes"] == (8, 16, 128)
        assert ds["bed"].encoding["fletcher32"] and ds["H_over_R"].encoding["fletcher32"]
        assert ds["steps"].dtype == np.int32 and ds["n_steps"].dtype == np.int64
        assert ds["streak_count"].dtype == np.int64 and ds["streak_index"].dtype == np.float64
        assert set(ds["regime"].values) <= {"none", "partial", "streaks"}
        for name in ("wall_time", "task_time", "core_radius", "H_over_R", "streak_penetration"):
            assert ds[name].dims == ("run",)
        for name, var in ds.variables.items():
            if name not in ("status", "message"):
                assert "units" in var.attrs and "long_name" in var.attrs, name
        a = ds.attrs
        assert a["sweep_spec"] == spec.text and a["sweep_spec_hash"] == spec.hash
        assert json.loads(a["sweep_axes"]) == [["omega_rpm"], ["fill"], ["delta_m"]]
        assert a["drumsweep_version"] and a["created"] and a["scene"] == "core"
        assert a["param_n_x"] == 32 and "param_fill" not in a and a["n_runs"] == 8
        assert a["session_runs"] == 8 and a["session_workers"] == 2
    assert not os.path.exists(f"{baseline}.parts")  # removed once complete


def test_same_data_as_run(baseline):
    spec = load_spec(SPEC)
    with xr.open_dataset(baseline) as ds:
        for i in range(spec.n_runs):
            ref = run(spec.params(i), progress=False, **spec.run_kwargs())
            one = single_run(ds, i)
            for name in list(ref.data_vars) + ["x"]:
                got, want = one[name].values, ref[name].values
                if VARIABLES[name].packed:  # stored to half a step of 1/32767
                    assert np.nanmax(np.abs(got - want)) <= 0.5 / FRACTION_STEPS + 3.1e-8
                    want = as_stored(name, want)
                assert got.dtype == want.dtype and np.array_equal(
                    got, want, equal_nan=True), (i, name)
            for key, value in ref.attrs.items():
                if key in TIMINGS or key.startswith("param_") or isinstance(value, str):
                    continue
                if key in ("species", "has_bed"):
                    assert ds.attrs[key] == value
                else:
                    assert one.attrs[key] == value, (i, key)
            assert one.attrs["param_fill"] == ref.attrs["param_fill"]


def test_moving_model_with_a_swept_f_c(client, tmp_path):
    # the moving model's series f_c_in_force next to the axis f_c
    spec = tiny_spec(params={"n_x": 32, "n_theta": 128, "model": "moving"},
                     axes={"f_c": [0.3, 0.35]})
    with sweep(spec, tmp_path / "m.nc", client=client, progress=False) as ds:
        assert (ds["status"] == "ok").all()
        assert ds["f_c"].dims == ("run",) and list(ds["f_c"].values) == [0.3, 0.35]
        assert ds["f_c_in_force"].dims == ("run", "rev")
        assert np.array_equal(ds["f_c_in_force"].values[1, 1:], np.full(16, 0.35))


def test_a_sweep_in_a_log_says_how_far_it_is(client, tmp_path, capsys):
    # stderr captured is not a terminal: progress=True prints lines, one when the runs
    # start and one per finished batch here (each an eighth, more than a tenth)
    sweep(SPEC, tmp_path / "log.nc", client=client, progress=True, batch_size=1).close()
    err = capsys.readouterr().err.splitlines()
    found = [re.match(r"^sweep: (\d)/8 runs \((\d+) %\)", s) for s in err]
    done = [int(m.group(1)) for m in found if m]
    assert done == list(range(9)), err
    assert [s for s, m in zip(err, found) if m][4].endswith(" left")
    assert err[-1].startswith(f"{tmp_path / 'log.nc'}: 8 runs ran in ")


def test_one_worker_gives_the_same_data_as_two(baseline, tmp_path):
    out = tmp_path / "one.nc"
    with sweep(SPEC, out, workers=1, progress=False) as one, xr.open_dataset(baseline) as two:
        assert one.attrs["session_workers"] == 1
        assert data_vars_equal(one, two) == []


def test_rerunning_a_complete_sweep_computes_nothing(baseline, client):
    before = os.stat(baseline).st_mtime_ns
    sweep(SPEC, baseline, client=client, progress=False).close()
    assert os.stat(baseline).st_mtime_ns == before


def test_failing_runs_are_isolated_and_reported(client, tmp_path):
    # dt_fixed = 0.04/omega breaks the CFL condition: drumsweep.run raises RunError
    spec = tiny_spec(params={"n_x": 32, "n_theta": 128, "dt_policy": "fixed"},
                     axes={"dt_fixed": [0.001, 0.04], "fill": [0.4, 0.6]})
    calls = []
    with sweep(spec, tmp_path / "f.nc", client=client, progress=False,
               callback=lambda i, s: calls.append((i, s))) as ds:
        assert list(ds["status"].values) == ["ok", "ok", "error", "error"]
        assert all("RunError" in m and "CFL" in m for m in ds["message"].values[2:])
        assert np.isnan(ds["q_mid"].values[2:]).all() and np.isfinite(ds["q_mid"].values[:2]).all()
        assert np.isnan(ds["streak_index"].values[2:]).all()
        assert (ds["task_time"].values > 0).all()
    assert sorted(calls) == [(0, "ok"), (1, "ok"), (2, "error"), (3, "error")]


def test_classify_nonfinite_and_defect():
    p = load_spec(SPEC).params(0)
    ds = run(p, "core", 0.25, progress=False)

    def parts(d):
        return RunOutput.from_dataset(d)

    assert classify(parts(ds), 1e-3) == ("ok", "")
    bad = ds.copy(deep=True)
    bad["q_mid"][3] = np.nan
    assert classify(parts(bad), 1e-3) == ("nonfinite", "non-finite values in q_mid")
    values = run_values(parts(bad), 1e-3)  # the data are kept for a look
    assert values["status"] == "nonfinite" and np.isnan(values["q_mid"][3])
    bed = ds.copy(deep=True)
    bed["bed"][0, 0] = np.inf
    assert classify(parts(bed), 1e-3)[0] == "nonfinite"  # NaN in a bed is "no bed", inf is not
    leak = ds.copy(deep=True)
    leak["volume_defect"][-1] = 2e-3 * ds.attrs["initial_volume"]
    status, message = classify(parts(leak), 1e-3)
    assert status == "defect" and "defect_tolerance = 0.001" in message
    assert classify(parts(leak), 1e-2)[0] == "ok"


def test_run_variables_keep_their_names_and_attributes_are_described(baseline):
    ds = run(Params(model="moving", n_x=32, n_theta=128), "core", 0.25, progress=False)
    assert not set(ds.variables) & set(Params.field_names())  # no clash with an axis
    numeric = {k for k, v in ds.attrs.items() if not k.startswith("param_")
               and not isinstance(v, str)}
    assert numeric - {"species", "has_bed"} <= set(RUN_SCALARS)  # those two: the scene's
    values = run_values(RunOutput.from_dataset(ds), 1e-3)
    assert set(values) >= set(ds.data_vars) | set(RUN_SCALARS) and set(values) <= set(VARIABLES)
    with xr.open_dataset(baseline) as sw:  # a sweep file describes them as the table does
        for name in ("bed_volume_exact", "q_mid", "bed", "streak_count"):
            assert {k: sw[name].attrs[k] for k in VARIABLES[name].attrs()} == \
                VARIABLES[name].attrs()
    meta = json.loads(ds.attrs["parameter_metadata"])
    assert list(meta) == Params.field_names()
    for name in Params.field_names():
        assert all(Params.field_meta(name)[k] for k in ("units", "long_name", "help"))
        assert meta[name] == drumsweep.output.param_meta(name)


def test_killed_worker_runs_are_retried(client, tmp_path):
    # longer runs (0.1-0.2 s each) so that the killed worker is busy
    spec = tiny_spec(revolutions=2.0, record_every_rev=0.0078125,
                     params={"n_x": 64, "n_theta": 256},
                     axes={"omega_rpm": [0.75, 1.0, 1.5, 2.0], "fill": [0.4, 0.5, 0.6]})
    pids = client.run(os.getpid)
    in_flight, victims = [], []

    def kill_once(index, status):
        busy = {a: keys for a, keys in client.processing().items() if keys and a in pids}
        if not victims and busy:  # kill a worker that is running runs of the sweep
            address = min(busy)
            in_flight.extend(busy[address])
            victims.append(pids[address])
            os.kill(pids[address], signal.SIGKILL)

    with sweep(spec, tmp_path / "k.nc", client=client, progress=False, callback=kill_once) as ds:
        assert (ds["status"].values == "ok").all() and ds.sizes["run"] == 12
        s = load_spec(spec)
        for i in (0, 11):
            ref = run(s.params(i), progress=False, **s.run_kwargs())
            assert np.array_equal(ds["bed"].values[i], as_stored("bed", ref["bed"].values),
                                  equal_nan=True)
    assert in_flight  # the worker died with runs of the sweep on it
    client.wait_for_workers(2, timeout=60)
    assert victims[0] not in client.run(os.getpid).values()


def test_other_spec_is_refused_and_overwrite_replaces(baseline, client, tmp_path, capsys):
    other = tiny_spec(revolutions=0.25)
    with pytest.raises(OutputError, match="different specification"):
        sweep(other, baseline, client=client, progress=False)
    spec_file = tmp_path / "other.toml"
    spec_file.write_text('scene = "core"\nrevolutions = 0.25\n[params]\nn_x = 32\nn_theta = 128\n'
                         '[axes]\nfill = [0.4, 0.6]\n')
    assert main(["sweep", str(spec_file), "-o", str(baseline), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("drumsweep: error: ") and "different specification" in err
    assert err.count("\n") == 1 and "--overwrite" in err
    assert not os.path.exists(f"{baseline}.parts")
    copy = tmp_path / "copy.nc"
    copy.write_bytes(baseline.read_bytes())
    with sweep(other, copy, client=client, overwrite=True, progress=False) as ds:
        assert ds.attrs["sweep_spec_hash"] == load_spec(other).hash and ds.sizes["rev"] == 9


def test_foreign_output_is_refused(tmp_path):
    plain = tmp_path / "plain.nc"
    xr.Dataset({"a": ("x", [1.0])}).to_netcdf(plain)
    with pytest.raises(OutputError, match="not a drumsweep sweep"):
        sweep(SPEC, plain, progress=False)
    text = tmp_path / "notes.nc"
    text.write_text("not netCDF")
    with pytest.raises(OutputError, match="cannot be read as netCDF"):
        sweep(SPEC, text, progress=False)
    assert text.read_text() == "not netCDF"
    assert sorted(os.listdir(tmp_path)) == ["notes.nc", "plain.nc"]  # no parts folder left
    with pytest.raises(ValueError, match="workers=0 is invalid"):
        sweep(SPEC, tmp_path / "new.nc", workers=0)
    assert sorted(os.listdir(tmp_path)) == ["notes.nc", "plain.nc"]


def test_batched_rows_equal_rows_written_one_by_one(tmp_path):
    """Parts of runs in any order, consolidated after each or once: the same file, failed
    runs among them."""
    # dt_fixed = 0.04/omega breaks the CFL condition: runs 2 and 3 fail (no data variables)
    spec = load_spec(tiny_spec(params={"n_x": 32, "n_theta": 128, "dt_policy": "fixed"},
                               axes={"dt_fixed": [0.001, 0.04, 0.002], "fill": [0.4, 0.5]}))
    recs = records(spec, range(spec.n_runs))
    assert [v["status"] for _, v in recs] == ["ok", "ok", "error", "error", "ok", "ok"]
    one = merge(tmp_path / "one.nc", spec, recs, range(spec.n_runs), True)
    batch = merge(tmp_path / "batch.nc", spec, recs, [5, 0, 1, 3, 2, 4], False)
    with xr.open_dataset(one) as one, xr.open_dataset(batch) as batch:
        assert data_vars_equal(one, batch, skip=()) == []
        assert list(batch["status"].values) == [v["status"] for _, v in recs]
        assert list(batch["message"].values) == [v["message"] for _, v in recs]


def test_runs_are_streamed_a_few_at_a_time(client, tmp_path):
    # 40 runs on 2 workers: about 2 per worker thread in flight, never the whole grid
    spec = tiny_spec(axes={"omega_rpm": [0.75, 1.0, 1.5, 2.0],
                           "fill": [0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.3, 0.25]})
    held = []
    with sweep(spec, tmp_path / "s.nc", client=client, progress=False,
               callback=lambda i, s: held.append(len(client.futures))) as ds:
        assert (ds["status"].values == "ok").all()
    assert len(held) == 40 and max(held) <= 8


def test_an_output_deleted_during_a_real_sweep_is_restored(client, tmp_path):
    from drumsweep.orchestrator import SweepWarning

    out = tmp_path / "d.nc"
    small = tiny_spec(axes={"fill": [0.35, 0.4, 0.45]})
    sweep(small, out, client=client, progress=False).close()
    deleted = []

    def delete_once(index, status):
        if not deleted and out.exists():
            os.remove(out)
            deleted.append(index)

    grown = tiny_spec(axes={"fill": [0.35, 0.4, 0.45, 0.5, 0.55, 0.6]})
    with pytest.warns(SweepWarning, match="restored from its parts folder"):
        ds = sweep(grown, out, client=client, progress=False, callback=delete_once,
                   batch_size=1)
    with ds:
        assert deleted and (ds["status"].values == "ok").all()
        assert ds.attrs["session_runs"] == 3  # the three stored runs were kept


def test_summary_names_warned_and_failed_runs():
    from drumsweep.orchestrator import summarize

    status = ["ok"] * 6 + ["error", "lost", "lost", "pending"]
    message = [""] * 10
    message[3] = message[5] = "RuntimeWarning: the initial layer did not become steady"
    assert summarize(status[:6], message[:6]) == "6 ok (2 with warnings: runs 3, 5), none failed"
    assert summarize(status, message) == ("6 ok (2 with warnings: runs 3, 5), 1 error (run 6), "
                                          "2 lost (runs 7, 8), 1 pending (run 9)")
    assert summarize(["ok"] * 20, ["w"] * 20).startswith(
        "20 ok (20 with warnings: runs 0, 1, 2, 3, 4, 5, 6, 7, ... (+12 more))")


def test_a_grid_past_max_runs_is_refused_before_anything(tmp_path, capsys):
    spec = tmp_path / "big.toml"
    spec.write_text('scene = "core"\nrevolutions = 0.5\n[params]\nn_x = 32\nn_theta = 128\n'
                    '[axes]\nomega_rpm = [0.75, 1.5]\nfill = {start = 0.3, stop = 0.6, '
                    'num = 6}\n')
    assert main(["sweep", str(spec), "-o", str(tmp_path / "big.nc"), "--max-runs", "10"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "12 runs (2 omega_rpm x 6 fill) are more than max_runs = 10" \
        in err and "--max-runs 12" in err
    assert sorted(os.listdir(tmp_path)) == ["big.toml"]


def test_dry_run_and_a_new_file_build_nothing_per_run(tmp_path, monkeypatch):
    from drumsweep.orchestrator import estimate
    from drumsweep.orchestrator.spec import SweepSpec

    spec = load_spec(tiny_spec(axes={"omega_rpm": [0.5 + 0.05 * k for k in range(50)],
                                     "fill": [round(0.2 + 0.01 * k, 2) for k in range(60)]}))
    calls = []
    real = SweepSpec.params
    monkeypatch.setattr(SweepSpec, "params", lambda self, i: calls.append(i) or real(self, i))
    est = estimate(spec, workers=2)
    # the samples and a few probes per axis value (110 values), not one per run (3000)
    assert est["n_runs"] == 3000 and len(calls) < 150
    calls.clear()
    layout = layout_of(spec)
    assert len(calls) < 150
    assert layout.run_coords["fill"][1][61] == 0.21
    assert layout.run_coords["omega_rpm"][1][61] == 0.55


def test_dry_run_disk_is_the_size_of_the_consolidated_output(baseline):
    """The dry run estimates OUT.nc (its layout, attributes and compressed rows), not the
    parts: from 3 of the 8 runs, within 10 % of the file the sweep wrote."""
    from drumsweep.orchestrator import estimate

    real = os.path.getsize(baseline)
    est = estimate(SPEC, samples=3)
    assert len(est["sample_runs"]) == 3
    assert real / 1.1 <= est["bytes"] <= real * 1.1, (est["bytes"], real)


def test_param_table_equals_one_params_per_run():
    from drumsweep.orchestrator.spec import param_table

    # size_ratio sets d_small, scheme sets cfl: fields that vary without being axes
    spec = load_spec(tiny_spec(axes={"omega_rpm": [0.75, 1.5], "size_ratio": [0.3, 0.5, 0.7],
                                     "scheme": ["upwind", "muscl"]}))
    rows = [spec.params(i).to_dict() for i in range(spec.n_runs)]
    const, varying = param_table(spec)
    assert sorted(varying) == ["cfl", "d_small", "omega_rpm", "scheme", "size_ratio"]
    for name in rows[0]:
        values = [r[name] for r in rows]
        assert varying[name] == values if name in varying else const[name] == values[0]


def test_local_cluster_runs_without_dask_profiler_unless_the_user_set_it():
    import dask
    import distributed  # noqa: F401  (its settings join dask's configuration)

    from drumsweep.orchestrator.cluster import LEAN_DASK, connect

    keys = list(LEAN_DASK)

    def settings():
        return [dask.config.get(k) for k in keys]

    outside = settings()
    with dask.config.set({"distributed.admin.tick.interval": "50ms"}):  # the user's own
        with connect(workers=1) as client:
            seen = list(client.run(settings).values())
    assert seen == [[False, "50ms", "5s"]]
    assert settings() == outside  # the parent's configuration is left as it was


def test_fraction_images_are_packed_to_half_a_step():
    f = np.concatenate([np.random.default_rng(3).random(10_000), [0.0, 1.0, 0.5]])
    f = f.astype(np.float32)  # as run() gives beds
    back = as_stored("bed", f)
    assert back.dtype == np.float32 and back[-3] == 0.0 and back[-2] == 1.0
    # half a step, and float32's rounding of k / 32767 when unpacked (at most 3.1e-8)
    err = np.abs(back.astype(np.float64) - f)
    assert err.max() <= 0.5 / FRACTION_STEPS + 3.1e-8 and err.max() > 0.49 / FRACTION_STEPS
    # no bed (NaN) and non-finite values are the fill value; values past [0, 1] are clipped
    odd = stack(["bed"], {"r": 1, "theta": 5},
                [{"bed": np.array([[np.nan, np.inf, -np.inf, -0.2, 1.3]], np.float32)}])["bed"]
    stored = as_stored("bed", odd)[0, 0]
    assert np.isnan(stored[:3]).all() and list(stored[3:]) == [0.0, 1.0]


def test_a_run_on_another_grid_is_an_error_by_name():
    rows = [{"q": np.zeros(4), "status": "ok", "message": "", "task_time": 1.0},
            {"q": np.zeros(5), "status": "ok", "message": "", "task_time": 2.0}]
    out = stack(["q", "status", "message", "task_time"], {"xi": 4}, rows)
    assert list(out["status"]) == ["ok", "error"] and list(out["task_time"]) == [1.0, 2.0]
    assert out["message"][1] == "q has shape (5,), the sweep's grid (4,)"
    assert np.isnan(out["q"][1]).all()


def test_cpu_time_is_the_runs_thread_over_set_up_and_loop():
    ds = run(Params(n_x=32, n_theta=128), "core", 0.5, progress=False)
    a = ds.attrs
    # CPU time of one thread cannot exceed the wall time of the same span
    assert 0 < a["cpu_time"] <= a["init_time"] + a["wall_time"] + a["compile_time"] + 0.01


@pytest.mark.parametrize("earlier", [None, "drumsweep-sweep-2"])
def test_a_sweep_file_of_an_earlier_format_is_read_and_grown(baseline, tmp_path, earlier):
    """A file of an earlier format (None: float32 beds, as sweep files stored them before
    beds were packed; both: the coordinate ``rev`` named ``time``) is read back decoded:
    growing it keeps its runs, packed and named as this format does."""
    old = tmp_path / "old.nc"
    with xr.open_dataset(baseline) as ds:
        ds = ds.load().rename(rev="time")
    if earlier is None:
        ds["bed"].encoding = {"dtype": "float32"}
        del ds.attrs["drumsweep_format"]
    else:
        ds.attrs["drumsweep_format"] = earlier
    ds.to_netcdf(old)
    grown = tiny_spec(axes={**SPEC["axes"], "delta_m": [0.01, 0.02, 0.03]})
    with sweep(grown, old, workers=1, progress=False) as new, xr.open_dataset(baseline) as ref:
        assert new.attrs["session_runs"] == 4 and (new["status"].values == "ok").all()
        assert new["bed"].encoding["dtype"] == np.int16 and new["q_mid"].dims == ("run", "rev")
        kept = [i for i in range(12) if i % 3 != 2]  # delta_m 0.01 and 0.02 of each point
        assert data_vars_equal(new.isel(run=kept).drop_vars(["run", "delta_m"]),
                               ref.drop_vars(["run", "delta_m"])) == []
    assert not os.path.exists(f"{old}.parts")


class _Cluster:
    """A context manager that records being entered and left, entering slowly."""

    def __init__(self, fail: bool = False):
        self.fail, self.log = fail, []

    def __enter__(self):
        import time

        time.sleep(0.2)
        if self.fail:
            raise OutputError("no cluster")
        self.log.append("entered")
        return "client"

    def __exit__(self, *exc):
        self.log.append(("left", exc[0]))
        return False


def test_the_cluster_starts_beside_the_warm_up_and_is_left_however_it_ends():
    from drumsweep.orchestrator.driver import _beside

    cl = _Cluster()
    with _beside(cl, lambda: 42) as (client, result, seconds):
        assert (client, result) == ("client", 42) and 0.2 <= seconds < 5
    assert cl.log == ["entered", ("left", None)]

    def failing_warm_up():
        raise RuntimeError("compile failed")

    cl = _Cluster()
    with pytest.raises(RuntimeError, match="compile failed"):
        with _beside(cl, failing_warm_up):
            pass
    assert cl.log == ["entered", ("left", RuntimeError)]  # waited for, then left

    cl = _Cluster(fail=True)
    with pytest.raises(OutputError, match="no cluster"):
        with _beside(cl, lambda: 42):
            pass
    assert cl.log == []
