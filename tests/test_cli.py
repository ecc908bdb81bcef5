"""The ``drumsweep`` command line: flags from Params, one-line errors, files written."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import shutil
import subprocess
import sys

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
    assert main(["run"]) == 2
    assert_one_line_error(capsys.readouterr().err, "--output")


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


def test_help_lists_every_flag_with_its_default(capsys):
    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in Params.field_names():
        assert "--" + name.replace("_", "-") in text
    assert "--omega-rpm X drum rotation rate [rev/min]. (default: 0.75)" in text
    assert "(default: 0.005)" in text  # --record-every-rev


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
        assert ds["time"].values[-1] == pytest.approx(0.5)
        assert list(ds["snapshot"].values) == pytest.approx([0.25, 0.5])
        assert f"{float(ds['q_mid'][-1]):.4f}" in lines[0]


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
