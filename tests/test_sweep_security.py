"""Stored data never runs code, and nobody else's files are taken for the sweep's own:
planted parts, a lock through a symbolic link, file modes, the local cluster's addresses,
and a file replaced while a sweep writes it."""

import os
import pickle
import stat

import numpy as np
import pytest
import xarray as xr
from sweep_helpers import main, records, tiny_spec

from drumsweep import run
from drumsweep.orchestrator import OutputError, SweepWarning, load_spec
from drumsweep.orchestrator.schema import FORMAT, layout_of, stack, write_part
from drumsweep.orchestrator.storage import SweepStore
from drumsweep.output import atomic_write

SPEC = tiny_spec(axes={"fill": [0.4, 0.5, 0.6]})


class _CreatesMarker:
    """Unpickling this object creates the file ``path``: proof that stored data ran code."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _forged(spec, index, sweep_id, path, as_run=None):
    """A part at ``path`` of run ``index``'s record with every float array zeroed (wrong
    data, if anything ever read it), stored as run ``as_run``."""
    layout = layout_of(spec)
    [(_, values)] = records(spec, [index])
    values = {k: np.zeros_like(v) if isinstance(v, np.ndarray) and v.dtype.kind == "f" else v
              for k, v in values.items()}
    write_part(str(path), layout, [index if as_run is None else as_run],
               stack(layout.variables, layout.sizes, [values]), sweep_id)


def _flip(path, n):
    """Invert ``n`` bytes in the middle of the file ``path``."""
    blob = bytearray(path.read_bytes())
    mid = len(blob) // 2 - n // 2
    blob[mid:mid + n] = bytes(b ^ 0xFF for b in blob[mid:mid + n])
    path.write_bytes(bytes(blob))


def _plant(parts, spec, marker):
    """Hostile and foreign files in ``parts``; returns their names."""
    parts.mkdir(mode=0o700, exist_ok=True)
    (parts / "part-000001-00000001.nc").write_bytes(pickle.dumps(_CreatesMarker(marker)))
    (parts / "part-000000-00000000.nc").write_bytes(pickle.dumps(_CreatesMarker(marker)))
    _forged(spec, 2, "another-sweep-id", parts / "part-000002-00000002.nc")
    (parts / "part-abc.nc").write_bytes(b"not a part")
    return ["part-000000-00000000.nc", "part-000001-00000001.nc", "part-000002-00000002.nc",
            "part-abc.nc"]


def test_planted_parts_never_run_and_the_sweep_completes(tmp_path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('scene = "core"\nrevolutions = 0.5\nrecord_every_rev = 0.03125\n'
                         '[params]\nn_x = 32\nn_theta = 128\n[axes]\nfill = [0.4, 0.5, 0.6]\n')
    spec = load_spec(spec_file)
    out = tmp_path / "p.nc"
    marker = tmp_path / "code-ran"
    planted = _plant(tmp_path / "p.nc.parts", spec, marker)
    assert main(["sweep", str(spec_file), "-o", str(out), "--workers", "1", "--quiet"]) == 0
    assert not marker.exists()
    err = capsys.readouterr().err.splitlines()
    warned = [line for line in err if line.startswith("drumsweep: warning: ")]
    assert len(warned) == 1 and "4 file(s)" in warned[0]
    assert all(name in warned[0] for name in planted)
    assert "another sweep" in warned[0] and "not a part name" in warned[0]
    with xr.open_dataset(out) as ds:
        assert (ds["status"].values == "ok").all() and ds.attrs["session_runs"] == 3
        ref = run(spec.params(2), progress=False, **spec.run_kwargs())
        assert np.array_equal(ds["q_mid"].values[2], ref["q_mid"].values)  # not the forgery
    assert not os.path.exists(f"{out}.parts")


def test_parts_of_another_owner_index_or_checksum_are_set_aside(tmp_path):
    spec = load_spec(SPEC)
    out = str(tmp_path / "o.nc")
    st = SweepStore.open(out, spec)
    [(i, values)] = records(spec, [0])
    st.add([i], stack(st.layout.variables, st.layout.sizes, [values]))
    st.release()  # a crash after the first commit: its part is kept
    parts = tmp_path / "o.nc.parts"
    sweep_id = st.sweep_id
    # parts with this sweep's id that must still not be read
    _forged(spec, 0, sweep_id, parts / "part-000001-00000001.nc")
    _forged(spec, 2, sweep_id, parts / "part-000002-00000002.nc")
    _flip(parts / "part-000002-00000002.nc", 4096)
    _forged(spec, 1, sweep_id, parts / "part-000099-00000099.nc", as_run=99)
    expected = {"part-000001-00000001.nc": "holds runs from 0, not from 1",
                "part-000002-00000002.nc": "damaged",
                "part-000099-00000099.nc": "runs outside this sweep"}
    if os.geteuid() == 0:  # a valid part that another user wrote
        _forged(spec, 1, sweep_id, parts / "part-000003-00000003.nc")
        os.chown(parts / "part-000003-00000003.nc", 65534, 65534)
        expected["part-000003-00000003.nc"] = "owned by uid 65534"
    with pytest.warns(SweepWarning) as caught:
        st = SweepStore.open(out, spec)
    text = str(caught[0].message)
    for name, why in expected.items():
        assert f"{name}: {why}" in text
    assert st.todo() == [1, 2]  # only run 0 was this sweep's
    assert sorted(os.listdir(parts / "set-aside")) == sorted(expected)
    st.release()


def test_a_parts_folder_of_another_user_is_refused_unread(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("needs root to create a folder owned by another user")
    parts = tmp_path / "x.nc.parts"
    marker = tmp_path / "code-ran"
    _plant(parts, load_spec(SPEC), marker)
    os.chown(parts, 65534, 65534)
    with pytest.raises(OutputError, match="not a parts folder of this user"):
        SweepStore.open(tmp_path / "x.nc", load_spec(SPEC))
    assert not marker.exists() and not (parts / "set-aside").exists()


def test_a_link_to_the_output_shares_its_lock_and_stays_a_link(tmp_path):
    spec = load_spec(SPEC)
    real, link = tmp_path / "real.nc", tmp_path / "link.nc"
    link.symlink_to(real)
    st = SweepStore.open(link, spec)
    with pytest.raises(OutputError, match="being written by another sweep"):
        SweepStore.open(real, spec)
    [(i, values)] = records(spec, [0])
    st.add([i], stack(st.layout.variables, st.layout.sizes, [values]))
    st.consolidate()
    with pytest.raises(FileExistsError, match="being written by a running sweep"):
        atomic_write(link, lambda tmp: open(tmp, "w").write("x"), overwrite=True)
    st.release()
    assert link.is_symlink() and real.is_file() and not (tmp_path / "link.nc.parts").exists()
    with xr.open_dataset(link) as ds:
        assert list(ds["status"].values) == ["ok", "pending", "pending"]
    # a plain file written through the link replaces the file it names, not the link
    other = tmp_path / "note.txt"
    (tmp_path / "note-link").symlink_to(other)
    atomic_write(tmp_path / "note-link", lambda tmp: open(tmp, "w").write("x"))
    assert (tmp_path / "note-link").is_symlink() and other.read_text() == "x"


def test_replaced_files_keep_their_mode(tmp_path):
    spec = load_spec(SPEC)
    plain = tmp_path / "plain.txt"
    atomic_write(plain, lambda tmp: open(tmp, "w").write("a"))
    os.chmod(plain, 0o600)
    atomic_write(plain, lambda tmp: open(tmp, "w").write("b"), overwrite=True)
    assert stat.S_IMODE(plain.stat().st_mode) == 0o600 and plain.read_text() == "b"
    out = tmp_path / "m.nc"
    a, b = records(spec, [0, 1])
    st = SweepStore.open(out, spec)
    st.add([a[0]], stack(st.layout.variables, st.layout.sizes, [a[1]]))
    st.consolidate()
    st.release()
    os.chmod(out, 0o640)
    st = SweepStore.open(out, spec)  # resume
    st.add([b[0]], stack(st.layout.variables, st.layout.sizes, [b[1]]))
    st.consolidate()
    st.release()
    assert stat.S_IMODE(out.stat().st_mode) == 0o640


def test_local_cluster_listens_on_loopback_only():
    psutil = pytest.importorskip("psutil")
    from drumsweep.orchestrator.cluster import connect

    def listening():
        me = psutil.Process()
        found = set()
        for p in [me, *me.children(recursive=True)]:
            # net_connections from psutil 6.0; connections before (the declared minimum is 5.9.4)
            conns = getattr(p, "net_connections", None) or p.connections
            found |= {(p.pid, c.laddr.ip, c.laddr.port) for c in conns(kind="inet")
                      if c.status == psutil.CONN_LISTEN}
        return found

    before = listening()
    with connect(workers=1) as client:
        new = listening() - before
        link = client.dashboard_link
    assert len(new) >= 3  # scheduler, dashboard, worker (and its nanny)
    assert {ip for _, ip, _ in new} == {"127.0.0.1"}, new
    assert link.startswith("http://127.0.0.1:")


def test_the_local_cluster_admits_only_this_process():
    """TLS with temporary credentials: a client without them (another user's process) can
    neither connect over TLS nor over plain TCP; ``secure=False`` is plain TCP."""
    from distributed import Client

    from drumsweep.orchestrator.cluster import connect

    with connect(workers=1) as client:
        address = client.scheduler.address
        assert address.startswith("tls://127.0.0.1:")
        assert client.submit(sum, [1, 2]).result() == 3
        for other in (address, address.replace("tls://", "tcp://")):
            with pytest.raises(Exception):  # noqa: B017 (TLS refuses in several ways)
                Client(other, timeout="3s", set_as_default=False)
    with connect(workers=1, secure=False) as client:
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")


def test_the_output_cannot_be_the_spec(tmp_path, capsys):
    spec_file = tmp_path / "small.toml"
    spec_file.write_text('scene = "core"\nrevolutions = 0.5\n[params]\nn_x = 32\nn_theta = 128\n'
                         '[axes]\nfill = [0.4, 0.6]\n')
    before = spec_file.read_bytes()
    link = tmp_path / "link.toml"
    link.symlink_to(spec_file)
    for out in (spec_file, link):
        code = main(["sweep", str(spec_file), "-o", str(out), "--overwrite", "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "is the sweep's specification" in err
    assert spec_file.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["link.toml", "small.toml"]


@pytest.mark.parametrize("text", ["not json", '{"format": "drumsweep-sweep-2"}',
                                  "[1, 2]", None])
def test_open_refuses_a_malformed_sweep_record_in_one_line(tmp_path, text):
    """``drumsweep.open`` reads the parts of a stopped sweep only with its sweep.json, checked
    as resuming checks it (this user's, well formed, this format): else one line, no raw
    JSON or key error."""
    import drumsweep

    spec = load_spec(SPEC)
    out = tmp_path / "o.nc"
    store = SweepStore.open(out, spec)
    [(i, values)] = records(spec, [1])
    store.add([i], stack(store.layout.variables, store.layout.sizes, [values]))
    store.release()  # stopped before the consolidation: the part is all there is
    info = tmp_path / "o.nc.parts" / "sweep.json"
    with drumsweep.open(out) as ds:  # well formed: the run is read from its part
        assert list(ds["status"].values) == ["pending", "ok", "pending"]
    if text is None:  # another format
        info.write_text(info.read_text().replace(f'"{FORMAT}"', '"drumsweep-sweep-9"'))
    else:
        info.write_text(text)
    with pytest.raises(OutputError) as exc:
        drumsweep.open(out)
    message = str(exc.value)
    assert "\n" not in message and str(info) in message and "not read" in message
