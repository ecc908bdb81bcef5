"""Batched tasks: several runs per dask task, each failing alone; batch sizes; sweeps
that grow."""

import json
import os
import re
import subprocess
import time

import numpy as np
import pytest
import xarray as xr
from sweep_helpers import TIMINGS, as_stored, command, kill_sweep, records, tiny_spec

from drumsweep.orchestrator import OutputError, SpecError, load_spec, spec_of, sweep
from drumsweep.orchestrator.schedule import Batches, choose_batch_size
from drumsweep.orchestrator.spec import growth_map
from drumsweep.orchestrator.storage import SweepStore

FAILING = tiny_spec(params={"n_x": 32, "n_theta": 128, "dt_policy": "fixed"},
                    axes={"dt_fixed": [0.001, 0.04], "fill": [0.4, 0.5, 0.6]})


def test_batch_size_follows_run_time_and_load_balance():
    assert choose_batch_size(0.25, 10_000, 8) == 20         # about 5 s of work per task
    assert choose_batch_size(0.05, 100_000, 8) == 100
    assert choose_batch_size(0.001, 10**6, 2) == 256        # capped
    assert choose_batch_size(0.01, 400, 2) == 10            # at least 20 tasks per thread
    assert choose_batch_size(0.25, 32, 2) == 1              # a small sweep: one run per task
    assert choose_batch_size(30.0, 100, 2) == 1


def make_batches(todo, batch_size):
    """Every batch of a fixed size, as a sweep hands them out."""
    return list(iter(Batches(todo, batch_size=batch_size).next, None))


def test_guided_batches_shrink_to_the_balance_size():
    todo = [i for i in range(2000) if i % 7]  # a resumed sweep: some runs done
    queue = Batches(todo, threads=4, seconds_per_run=0.1)
    assert queue.smallest == choose_batch_size(0.1, len(todo), 4) == 21  # by balance
    sizes, lefts, batches = [], [], []
    while True:
        lefts.append(queue.left)
        b = queue.next()
        if b is None:
            break
        batches.append(b)
        sizes.append(len(b))
        if len(batches) == 3:
            queue.observe(36, 36 * 0.025)  # measured: 25 ms per run, 200 runs in 5 s
    assert sum(batches, []) == todo  # every run once, in order
    assert sizes[:3] == [50, 50, 50]  # the estimate: 50 runs in 5 s
    assert sizes[3] == min(200, -(-lefts[3] // 8))  # measured: 200 in 5 s, or the share
    for s, left in zip(sizes, lefts):  # at most 1/(2 x 4 threads) of what is left
        assert s <= max(-(-left // 8), 21), (s, left)
    assert all(b <= a for a, b in zip(sizes[3:], sizes[4:]))  # they shrink
    assert all(s == 21 for s in sizes[-6:-1])  # and end at the balance size
    assert len(batches) < len(make_batches(todo, 21)) / 2


def test_fixed_batches_hand_out_every_run_once():
    todo = [0, 1, 2, 5, 6, 7, 8, 9, 10, 11, 13]
    assert make_batches(todo, 4) == [[0, 1, 2, 5], [6, 7, 8, 9], [10, 11, 13]]


# ------------------------------------------------------------------ real sweeps
def test_failures_inside_a_batch_fail_alone(tmp_path):
    calls = []
    with sweep(FAILING, tmp_path / "f.nc", workers=1, progress=False, batch_size=4,
               callback=lambda i, s: calls.append((i, s))) as ds:
        assert list(ds["status"].values) == ["ok"] * 3 + ["error"] * 3
        assert np.isfinite(ds["q_mid"].values[:3]).all() and np.isnan(ds["q_mid"].values[3:]).all()
        assert ds.attrs["session_batch_size"] == 4
        [(_, one)] = records(load_spec(FAILING), [1])
        assert np.array_equal(ds["bed"].values[1], as_stored("bed", one["bed"]), equal_nan=True)
    assert sorted(calls) == [(0, "ok"), (1, "ok"), (2, "ok"), (3, "error"), (4, "error"),
                             (5, "error")]


def test_batched_file_equals_unbatched(tmp_path):
    spec = tiny_spec()
    with sweep(spec, tmp_path / "a.nc", workers=1, progress=False, batch_size=1) as a, \
            sweep(spec, tmp_path / "b.nc", workers=2, progress=False, batch_size=3) as b:
        for name in a.data_vars:
            if name in TIMINGS:
                continue
            assert np.array_equal(a[name].values, b[name].values,
                                  equal_nan=a[name].dtype.kind == "f"), name


def test_growing_a_sweep_runs_only_the_new_points(tmp_path):
    out = tmp_path / "g.nc"
    small = tiny_spec(axes={"omega_rpm": [0.75, 1.5], "fill": [0.4, 0.6]})
    with sweep(small, out, workers=1, progress=False) as ds:
        before = ds.load()
    big = tiny_spec(axes={"omega_rpm": [0.75, 1.0, 1.5], "fill": [0.4, 0.6],
                          "delta_m": [0.01, 0.02]})  # delta_m's default is 0.01
    ran = []
    with sweep(big, out, workers=1, progress=False, callback=lambda i, s: ran.append(i)) as ds:
        assert ds.sizes["run"] == 12 and (ds["status"].values == "ok").all()
        where = growth_map(load_spec(small), load_spec(big))
        assert sorted(set(range(12)) - set(ran)) == sorted(where.tolist())
        for name in ("q_mid", "bed", "task_time"):  # stored runs kept as they were
            assert np.array_equal(ds[name].values[where], before[name].values, equal_nan=True)
        assert (ds["delta_m"].values[where] == 0.01).all()
    pts = spec_of(out).with_points({"omega_rpm": [0.9], "fill": [0.5], "delta_m": [0.015]})
    ran.clear()
    with sweep(pts, out, workers=1, progress=False, callback=lambda i, s: ran.append(i)) as ds:
        assert ran == [12]
        assert list(ds["on_grid"].values) == [1] * 12 + [0]
        assert float(ds["fill"][12]) == 0.5
        import drumsweep

        assert drumsweep.grid(ds).sizes["omega_rpm"] == 3  # the point is not on the grid
        assert drumsweep.orchestrator.scattered(ds).sizes["run"] == 1


@pytest.mark.parametrize("change,reason", [
    ({"params": {"n_x": 16, "n_theta": 128}}, "n_x (the resolution) is 32 in the stored sweep"),
    ({"scene": "mixed"}, "scene is 'core' in the stored sweep and 'mixed' here"),
    ({"axes": {"omega_rpm": [0.75], "fill": [0.4, 0.6]}}, "stored run 2 (omega_rpm=1.5"),
    ({"revolutions": 0.25}, "revolutions is 0.5 in the stored sweep"),
])
def test_growth_that_would_make_stored_runs_wrong_is_refused(change, reason):
    with pytest.raises(SpecError, match=re.escape(reason)):
        growth_map(load_spec(tiny_spec()), load_spec(tiny_spec(**change)))


def test_points_are_checked():
    spec = load_spec(tiny_spec())
    with pytest.raises(SpecError, match="missing fill"):
        spec.with_points({"omega_rpm": [0.8]})
    with pytest.raises(SpecError, match="is a run of the grid"):
        spec.with_points({"omega_rpm": [0.75], "fill": [0.4]})
    with pytest.raises(SpecError, match="points.fill.*allowed a finite number"):
        spec.with_points({"omega_rpm": [0.8], "fill": ["x"]})
    with pytest.raises(SpecError, match="fill"):  # Params refuses the value
        spec.with_points({"omega_rpm": [0.8], "fill": [1.5]})
    # a Params field of text values (the refined regime map's layer_model axis): strings
    text = load_spec(tiny_spec(axes={"omega_rpm": [0.75, 1.5],
                                     "layer_model": ["paper", "hydrostatic"]}))
    grown = text.with_points({"omega_rpm": [1.1], "layer_model": ["hydrostatic"]})
    assert grown.params(grown.n_runs - 1).layer_model == "hydrostatic"
    with pytest.raises(SpecError, match="points.layer_model.*allowed a string"):
        text.with_points({"omega_rpm": [1.1], "layer_model": [1.0]})
    with pytest.raises(SpecError, match="layer_model='bogus' is invalid"):
        text.with_points({"omega_rpm": [1.1], "layer_model": ["bogus"]})


@pytest.mark.slow
def test_growing_after_a_sigkill(tmp_path):
    small = tiny_spec(revolutions=2.0, params={"n_x": 64, "n_theta": 256},
                      axes={"omega_rpm": [0.75, 1.5], "fill": [0.4, 0.6]})
    big = dict(small, axes={"omega_rpm": [0.75, 1.0, 1.25, 1.5],
                            "fill": [0.35, 0.4, 0.45, 0.5, 0.55, 0.6]})
    out = tmp_path / "g.nc"
    sweep(small, out, workers=1, progress=False).close()
    big_file = tmp_path / "big.json"
    big_file.write_text(json.dumps(big))
    # the CLI reads TOML; write the big spec as TOML through the dict's JSON form
    toml = tmp_path / "big.toml"
    toml.write_text(_toml(big))
    with open(tmp_path / "log", "w") as log:
        proc = subprocess.Popen(command("sweep", toml, "-o", out, "--workers", "1", "--quiet",
                                        "--batch-size", "2"),
                                start_new_session=True, stdout=log, stderr=log)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            parts = f"{out}.parts"
            if os.path.isdir(parts) and sum(n.endswith(".nc") and n.startswith("part-")
                                            for n in os.listdir(parts)) >= 2:
                break
            time.sleep(0.02)
        kill_sweep(proc)
    ran = []
    with sweep(load_spec(toml), out, workers=1, progress=False,
               callback=lambda i, s: ran.append(i)) as ds:
        assert ds.sizes["run"] == 24 and (ds["status"].values == "ok").all()
        assert 0 < len(ran) <= 24 - 4 - 4  # the 4 stored runs and 2 batches were not redone
        ref = load_spec(toml)
        for i, one in records(ref, (0, 23, sorted(set(range(24)) - set(ran))[-1])):
            assert np.array_equal(ds["q_mid"].values[i], one["q_mid"]), i


def _toml(spec: dict) -> str:
    lines = []
    for key, value in spec.items():
        if not isinstance(value, dict):
            lines.append(f"{key} = {json.dumps(value)}")
    for key, value in spec.items():
        if isinstance(value, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in value.items()]
    return "\n".join(lines) + "\n"


def test_a_grown_file_is_refused_by_the_old_spec(tmp_path):
    out = tmp_path / "g.nc"
    small = tiny_spec(axes={"omega_rpm": [0.75], "fill": [0.4]})
    sweep(small, out, workers=1, progress=False).close()
    sweep(tiny_spec(axes={"omega_rpm": [0.75], "fill": [0.4, 0.6]}), out, workers=1,
          progress=False).close()
    with pytest.raises(OutputError, match="cannot resume or grow: stored run 1"):
        SweepStore.open(out, load_spec(small))
    with xr.open_dataset(out) as ds:
        assert ds.sizes["run"] == 2
