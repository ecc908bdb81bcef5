"""The ``drumsweep`` command line: flags from Params, one-line errors, files written."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import shutil
import subprocess
import sys
import typing

import matplotlib.image as mpimg
import numpy as np
import pytest
import xarray as xr

from drumsweep import Params
from drumsweep.cli import build_parser, main, params_from_args

# coarse grid, record interval a multiple of 1/160 rev
FAST = ["--n-x", "40", "--n-theta", "160", "--record-every-rev", "0.025", "--quiet"]


def assert_one_line_error(err: str, *needles: str) -> None:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("drumsweep: error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, err)


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    """One short run through the CLI: (path, exit status, stdout)."""
    path = tmp_path_factory.mktemp("cli") / "run.nc"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["run", "-o", str(path), "--scene", "core", "--revolutions", "0.5",
                   "--snapshot-every-rev", "0.25", "--fill", "0.55", "--f-c", "0.37,0.32",
                   *FAST])
    return path, rc, out.getvalue()


# ------------------------------------------------------------------ bad input
BAD_RUN = [
    (["--fill", "1.5"], ("fill", "1.5")),
    (["--size-ratio", "0"], ("size_ratio", "0")),
    (["--n-x", "15"], ("n_x", "15")),
    (["--scene", "nope"], ("scene", "nope")),
    (["--revolutions", "-1"], ("revolutions", "-1")),
    (["--beta-small-deg", "20"], ("beta_small_deg", "20")),
    (["--n-x", "abc"], ("--n-x", "abc")),
    (["--f-c", "0.3,x"], ("--f-c", "0.3,x")),
    (["--f-c", "0.37,1.2"], ("f_c", "1.2")),
    (["--fraction", "0.3"], ("fraction", "0.3", "core")),  # option of another scene
    (["--scene", "mixed", "--fraction", "2"], ("fraction", "2")),
    (["--record-every-rev", "0.003"], ("record_every_rev", "0.003")),
    (["--bogus", "1"], ("--bogus",)),
    # drumsweep.RunError: the fixed step breaks the CFL condition
    (["--dt-policy", "fixed", "--dt-fixed", "0.0078", "--n-x", "200", "--n-theta", "800"],
     ("dt_fixed", "0.0078")),
    # values without a finite physical range, or runs this machine cannot hold
    (["--record-every-rev", "inf"], ("record_every_rev=inf",)),
    (["--snapshot-every-rev", "inf"], ("snapshot_every_rev=inf",)),
    (["--d-large", "0"], ("d_large=0.0", "5e-05 <= d_large")),
    (["--revolutions", "1e12"], ("revolutions=1000000000000.0", "memory", "available")),
    (["--n-x", "200000000"], ("n_x=200000000", "<= 1000000")),
    (["--n-r", "10000000"], ("n_r=10000000", "<= 1000000")),
    (["--R", "1e300"], ("R=1e+300", "<= 10")),
    (["--omega-rpm", "1e-300"], ("omega_rpm=1e-300",)),
    (["--size-ratio", "1e-300"], ("size_ratio=1e-300", "0.15 <=")),
    (["--omega-rpm", "60"], ("omega_rpm=60.0", "Froude")),
    (["--revolutions", "1.0003"], ("revolutions=1.0003", "1/n_theta", "nearest")),
    (["--defect-tolerance", "-1"], ("defect_tolerance=-1.0",)),
]


@pytest.mark.parametrize("bad, needles", BAD_RUN, ids=[" ".join(b) for b, _ in BAD_RUN])
def test_bad_run_input_is_one_line_exit_2(bad, needles, tmp_path, capsys):
    out = tmp_path / "out.nc"
    rc = main(["run", "-o", str(out), "--revolutions", "0.1", *FAST, *bad])
    assert rc == 2
    assert_one_line_error(capsys.readouterr().err, *needles)
    assert os.listdir(tmp_path) == []  # neither the output nor a temporary file


def test_missing_subcommand_and_output_are_usage_errors(capsys):
    assert main([]) == 2
    assert_one_line_error(capsys.readouterr().err, "COMMAND")


def test_outputs_are_named_from_the_scene_and_the_input(good_run, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--scene", "core", "--revolutions", "0.1", *FAST]) == 0
    assert capsys.readouterr().out.startswith("core.nc: scene core, 0.1 rev")
    shutil.copy(good_run[0], "mine.nc")
    assert main(["plot", "bed", "mine.nc"]) == 0 and main(["plot", "series", "mine.nc"]) == 0
    assert sorted(os.listdir()) == ["core.nc", "mine-bed.png", "mine-series.png", "mine.nc"]
    assert main(["run", "--scene", "core", "--revolutions", "0.1", *FAST]) == 2
    assert_one_line_error(capsys.readouterr().err, "core.nc", "--overwrite")


def test_existing_output_is_kept_without_overwrite(tmp_path, capsys):
    out = tmp_path / "run.nc"
    out.write_bytes(b"keep me")
    rc = main(["run", "-o", str(out), "--revolutions", "0.1", *FAST])
    assert rc == 2
    assert_one_line_error(capsys.readouterr().err, str(out), "--overwrite")
    assert out.read_bytes() == b"keep me"


def test_missing_output_folder(tmp_path, capsys):
    out = tmp_path / "nowhere" / "run.nc"
    assert main(["run", "-o", str(out), "--revolutions", "0.1", *FAST]) == 2
    assert_one_line_error(capsys.readouterr().err, "nowhere")
    assert not out.parent.exists()


@contextlib.contextmanager
def read_only_folder(path):
    """``path`` made a folder no file can be created in (chmod; ``chattr +i`` for root)."""
    path.mkdir()
    path.chmod(0o555)
    immutable = False
    try:
        try:
            (path / "probe").touch()
        except OSError:
            pass
        else:  # root ignores the mode
            (path / "probe").unlink()
            immutable = shutil.which("chattr") is not None and subprocess.run(
                ["chattr", "+i", str(path)], capture_output=True, check=False).returncode == 0
            if not immutable:
                pytest.skip("cannot make a read-only folder here")
        yield path
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(path)], check=True)
        path.chmod(0o755)


@pytest.mark.parametrize("target", ["empty", "folder path", "folder", "read-only folder"])
def test_output_is_checked_before_the_run(target, tmp_path, monkeypatch, capsys):
    """A path no file can be written to stops before any computing, with one line."""
    import drumsweep

    calls = []
    monkeypatch.setattr(drumsweep, "run", lambda *a, **k: calls.append(a))
    monkeypatch.chdir(tmp_path)
    with contextlib.ExitStack() as stack:
        out, needle = {
            "empty": ("", "''"),
            "folder path": ("x.nc/", "x.nc/"),
            "folder": (str(tmp_path), "names a folder"),
            "read-only folder": (None, "cannot be written"),
        }[target]
        if out is None:
            out = str(stack.enter_context(read_only_folder(tmp_path / "ro")) / "x.nc")
        assert main(["run", "-o", out, "--revolutions", "0.1", *FAST]) == 2
    assert_one_line_error(capsys.readouterr().err, needle)
    assert calls == []  # the model never ran
    assert sorted(os.listdir(tmp_path)) == (["ro"] if target == "read-only folder" else [])
    if target == "read-only folder":
        assert os.listdir(tmp_path / "ro") == []


def test_check_output_path_refuses_what_cannot_be_a_file(tmp_path):
    """The check ``drumsweep sweep -o`` shares: no file name, a folder path, a missing folder."""
    from drumsweep.cli.common import CLIError, check_output_path

    for path, words in [("", "''"), (str(tmp_path / "new.nc") + os.sep, "names a folder"),
                        (str(tmp_path), "names a folder"),
                        (str(tmp_path / "none" / "x.nc"), "does not exist")]:
        with pytest.raises(CLIError, match=words):
            check_output_path(path)
    existing = tmp_path / "old.nc"
    existing.write_bytes(b"kept")
    check_output_path(str(existing))  # replacing it or not is the caller's decision
    assert sorted(os.listdir(tmp_path)) == ["old.nc"]


@pytest.mark.parametrize("out", ["", "new.nc/"])
def test_sweep_output_path_is_checked_first(out, tmp_path, monkeypatch, capsys):
    from sweep_helpers import TINY_TOML

    from drumsweep.orchestrator import driver

    def no_sweep(*args, **kwargs):
        raise AssertionError("the sweep started")

    monkeypatch.setattr(driver, "sweep", no_sweep)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(TINY_TOML)
    assert main(["sweep", "tiny.toml", "-o", out, "--quiet"]) == 2
    assert_one_line_error(capsys.readouterr().err, repr(out))
    assert sorted(os.listdir(tmp_path)) == ["tiny.toml"]  # no tiny.nc, no empty new.nc/


@pytest.mark.parametrize("figure", ["bed", "series"])
def test_plot_missing_and_unreadable_input(figure, tmp_path, capsys):
    png = tmp_path / "x.png"
    assert main(["plot", figure, str(tmp_path / "missing.nc"), "-o", str(png)]) == 2
    assert_one_line_error(capsys.readouterr().err, "missing.nc")
    junk = tmp_path / "junk.nc"
    junk.write_text("not a netCDF file\n")
    assert main(["plot", figure, str(junk), "-o", str(png)]) == 2
    assert_one_line_error(capsys.readouterr().err, "junk.nc")
    assert not png.exists()


def test_plot_bad_requests(good_run, tmp_path, capsys):
    path = str(good_run[0])
    png = tmp_path / "bed.png"
    assert main(["plot", "bed", path, "-o", str(png), "--snapshot", "7"]) == 2
    assert_one_line_error(capsys.readouterr().err, "snapshot", "7")
    assert main(["plot", "bed", path, "-o", str(tmp_path / "bed.xyz")]) == 2
    assert_one_line_error(capsys.readouterr().err, "xyz")
    nobed = tmp_path / "nobed.nc"
    xr.load_dataset(path).drop_vars(["bed", "bed_snapshots"]).to_netcdf(nobed)
    assert main(["plot", "bed", str(nobed), "-o", str(png)]) == 2
    assert_one_line_error(capsys.readouterr().err, "no bed")
    png.write_bytes(b"old")
    assert main(["plot", "series", path, "-o", str(png)]) == 2
    assert_one_line_error(capsys.readouterr().err, "exists")
    assert png.read_bytes() == b"old"
    assert sorted(os.listdir(tmp_path)) == ["bed.png", "nobed.nc"]


def _console_script() -> str:
    found = shutil.which("drumsweep", path=os.path.dirname(sys.executable))
    assert found, "the drumsweep console script is not installed next to the interpreter"
    return found


@pytest.mark.parametrize("how", ["script", "module"])
def test_bad_input_in_a_subprocess(how, tmp_path):
    cmd = [_console_script()] if how == "script" else [sys.executable, "-m", "drumsweep"]
    out = tmp_path / "out.nc"
    res = subprocess.run([*cmd, "run", "--fill", "1.5", "-o", str(out), *FAST],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert res.stdout == ""
    assert_one_line_error(res.stderr, "fill", "1.5")
    assert not out.exists()
    res = subprocess.run([*cmd, "plot", "bed", str(tmp_path / "missing.nc"), "-o",
                          str(tmp_path / "bed.png")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert_one_line_error(res.stderr, "missing.nc")
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------- the parser
def _cli_value(value) -> str:
    if value is None:
        return "none"
    if isinstance(value, tuple):
        return ",".join(map(repr, value))
    return str(value)


def test_every_params_field_has_a_flag():
    """Giving every field its default through the flags reproduces Params()."""
    argv = ["run", "-o", "x.nc"]
    for f in dataclasses.fields(Params):
        if not f.name.startswith("_"):
            argv += ["--" + f.name.replace("_", "-"), _cli_value(f.default)]
    assert params_from_args(build_parser().parse_args(argv)) == Params()


def test_flag_types_and_unset_flags():
    args = build_parser().parse_args(
        ["run", "-o", "x.nc", "--n-x", "40", "--n-r", "none", "--size-ratio", "0.5",
         "--f-c", "0.37,0.32", "--omega-rpm", "1.5", "--model", "static"])
    assert not hasattr(args, "param_fill")  # unset flags are not passed at all
    p = params_from_args(args)
    assert type(p.n_x) is int and p.n_x == 40
    assert p.n_r == 20  # none -> n_x // 2
    assert p.size_ratio == 0.5 and p.d_small == pytest.approx(1.5e-3)
    assert p.f_c == (0.37, 0.32)
    assert p.omega_rpm == 1.5 and p.fill == Params().fill
    args = build_parser().parse_args(["run", "-o", "x.nc", "--f-c", "0.4"])
    assert params_from_args(args).f_c == 0.4


def test_help_lists_every_flag_with_its_range_and_default(capsys):
    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    bare = "".join(text.split())  # argparse also wraps after hyphens
    for name in Params.field_names():
        meta = Params.field_meta(name)
        default = dataclasses.fields(Params)[Params.field_names().index(name)].default
        entry = (f"--{name.replace('_', '-')} {build_metavar(name)} {meta['help']} Allowed: "
                 f"{Params.allowed(name)}. (default: {default})")
        assert "".join(entry.split()) in bare, name
    assert "--omega-rpm X drum rotation rate [rev/min]; with R and g also a Froude number" in text
    assert "Allowed: 0.01 <= omega_rpm <= 100" in text
    assert "(default: 0.005)" in text  # --record-every-rev


def build_metavar(name: str) -> str:
    """The metavar argparse shows for the flag of field ``name``."""
    from drumsweep.cli.common import _flag_type

    return _flag_type(name, typing.get_type_hints(Params)[name])[1]


def test_bead_diameters_have_their_own_help(capsys):
    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    small = text.split("--d-small X ", 1)[1].split("(default:", 1)[0]
    large = text.split("--d-large X ", 1)[1].split("(default:", 1)[0]
    assert small != large
    assert "small beads" in small and "large beads" not in small
    assert "large beads" in large and "at most R / 10" in large


# ------------------------------------------------------------------ good runs
def test_run_writes_the_dataset(good_run):
    path, rc, out = good_run
    assert rc == 0
    lines = out.splitlines()
    assert len(lines) == 1
    assert str(path) in lines[0] and "q_mid" in lines[0] and "volume_defect" in lines[0]
    assert [f for f in os.listdir(path.parent) if f != "run.nc"] == []  # no temporary left
    with xr.open_dataset(path) as ds:
        for name in ("q_mid", "uA_mid", "uB_mid", "delta_mid", "bed", "bed_snapshots", "delta"):
            assert name in ds
        assert ds.attrs["param_fill"] == 0.55
        assert ds.attrs["param_n_x"] == 40
        assert list(ds.attrs["param_f_c"]) == [0.37, 0.32]
        assert ds.attrs["scene"] == "core"
        assert ds["rev"].values[-1] == pytest.approx(0.5)
        assert list(ds["snapshot"].values) == pytest.approx([0.25, 0.5])
        assert f"{float(ds['q_mid'][-1]):.4f}" in lines[0]


def test_clipping_warns_in_one_line_and_in_the_file(tmp_path, capsys):
    """The issue's case: a pure layer from rest at 10 rpm creates about a quarter of its volume."""
    out = tmp_path / "rest.nc"
    rc = main(["run", "--scene", "pure", "--start", "rest", "--omega-rpm", "10", "--revolutions",
               "2", "-o", str(out), *FAST])
    assert rc == 0
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("drumsweep: warning: positivity clipping created 0.2")
    assert "defect_tolerance = 0.001" in lines[0]
    with xr.open_dataset(out) as ds:
        assert 0.2 < ds.attrs["volume_created_fraction"] < 0.3
        assert ds.attrs["warnings"] == lines[0].removeprefix("drumsweep: warning: ")
    rc = main(["run", "--scene", "pure", "--start", "rest", "--omega-rpm", "10", "--revolutions",
               "2", "-o", str(out), "--overwrite", "--defect-tolerance", "0.5", *FAST])
    assert rc == 0 and capsys.readouterr().err == ""


def test_overwrite_replaces_and_scene_options_pass(tmp_path, capsys):
    out = tmp_path / "run.nc"
    out.write_bytes(b"old")
    rc = main(["run", "-o", str(out), "--overwrite", "--scene", "mixed", "--fraction", "0.25",
               "--revolutions", "0.25", "--snapshot-every-rev", "0", *FAST])
    assert rc == 0, capsys.readouterr().err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["scene_options"] == '{"fraction": 0.25}'
        assert "bed_snapshots" not in ds
        bed = ds["bed"].values
        area = np.broadcast_to(ds["r"].values[:, None], bed.shape)  # cell area ~ r
        inside = ~np.isnan(bed)
        assert np.average(bed[inside], weights=area[inside]) == pytest.approx(0.25, abs=0.02)


def _grey(img: np.ndarray) -> np.ndarray:
    return img[..., :3].mean(axis=-1)


def test_plot_commands_write_pngs(good_run, tmp_path, capsys):
    path = str(good_run[0])
    bed, snap, series = (tmp_path / n for n in ("bed.png", "snap.png", "series.png"))
    assert main(["plot", "bed", path, "-o", str(bed)]) == 0
    assert main(["plot", "bed", path, "-o", str(snap), "--snapshot", "0.3"]) == 0
    assert main(["plot", "series", path, "-o", str(series), "--dpi", "80"]) == 0
    assert capsys.readouterr().err == ""
    img = mpimg.imread(bed)
    h, w = img.shape[:2]
    assert h > 300 and w > 300
    # the drum is in the middle: a light core (small beads) inside a dark ring (large)
    g = _grey(img[h // 4: 3 * h // 4, w // 8: 5 * w // 8])
    assert np.mean(g < 0.35) > 0.05
    assert np.mean((g > 0.75) & (g < 0.95)) > 0.05
    assert mpimg.imread(snap).shape == img.shape
    s = mpimg.imread(series)
    blue = (s[..., 2] - s[..., 0]) > 0.3  # the u_A line
    assert blue.sum() > 50
    assert sorted(os.listdir(tmp_path)) == ["bed.png", "series.png", "snap.png"]


def test_written_files_get_the_usual_permissions(tmp_path):
    import os

    from drumsweep.output import atomic_write

    out = tmp_path / "x.txt"
    atomic_write(out, lambda tmp: open(tmp, "w").write("x"))
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == (0o666 & ~umask)


def test_run_in_a_log_prints_no_progress_bar_and_reports_compile_time_apart(tmp_path):
    """stderr a pipe (a CI log): no tqdm bar even without --quiet; the summary line
    gives the run time, and the file says how much of the wall time was compilation."""
    out = tmp_path / "r.nc"
    fast = [a for a in FAST if a != "--quiet"]
    res = subprocess.run([_console_script(), "run", "--revolutions", "0.5", "-o", str(out),
                          *fast], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "rev [" not in res.stderr and "it/s" not in res.stderr
    assert " rev in " in res.stdout
    with xr.open_dataset(out) as ds:
        assert ds.attrs["compile_time"] >= 0.0
        assert ds.attrs["wall_time"] > 0.0


@pytest.mark.slow
def test_run_with_an_empty_cache_says_it_compiles(tmp_path):
    from drumsweep.kernels.config import COMPILING_NOTICE, COMPILING_TICK

    out = tmp_path / "r.nc"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    res = subprocess.run([_console_script(), "run", "--revolutions", "0.25", "-o", str(out),
                          "--n-x", "40", "--n-theta", "160"], capture_output=True, text=True,
                         timeout=900, env=env)
    assert res.returncode == 0, res.stderr
    assert COMPILING_NOTICE in res.stderr
    assert ", compiling " in res.stdout
    with xr.open_dataset(out) as ds:
        assert ds.attrs["compile_time"] > 1.0
        assert ds.attrs["compile_time"] > ds.attrs["wall_time"]
        compiling = ds.attrs["compile_time"]
    # a line at least every COMPILING_TICK s while compiling: no long silence
    ticks = [line for line in res.stderr.splitlines() if line.startswith("drumsweep: compiling (")]
    assert len(ticks) >= int(compiling // COMPILING_TICK) - 1
    done = [int(t.split(", ")[1].split()[0]) for t in ticks]
    assert done == sorted(done)
