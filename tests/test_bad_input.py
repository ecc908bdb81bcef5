"""Bad input of every kind is refused in one line, before anything is read, run or written.

Each class: ``drumsweep: error: <message naming the value or file and what is allowed>``
on one line of stderr, exit status 2, no traceback, and the folder as it was (no
output, no parts folder, no temporary file; an input left as it was).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess

import numpy as np
import pytest
import xarray as xr
from sweep_helpers import TINY_TOML, command

from drumsweep.cli import main
from drumsweep.orchestrator.spec import MAX_SPEC_BYTES, MAX_SPEC_NESTING, SpecError, load_spec


def assert_refused(rc: int, err: str, *needles: str) -> None:
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("drumsweep: error: "), err
    for needle in needles:
        assert needle in lines[0], (needle, err)


def listing(folder) -> dict[str, object]:
    """Every entry of ``folder``: a file's sha256 (a large one's size and time), a link's
    target, a FIFO or a folder."""
    out: dict[str, object] = {}
    for name in sorted(os.listdir(folder)):
        path = os.path.join(folder, name)
        st = os.lstat(path)
        if os.path.islink(path):
            out[name] = "-> " + os.readlink(path)
        elif os.path.isfile(path) and st.st_size > 2 * MAX_SPEC_BYTES:
            out[name] = (st.st_size, st.st_mtime_ns)
        elif os.path.isfile(path):
            with open(path, "rb") as fh:
                out[name] = hashlib.sha256(fh.read()).hexdigest()
        else:
            out[name] = "other"
    return out


@pytest.fixture
def no_sweep(monkeypatch):
    """The sweep made to fail if a refused command gets as far as running."""
    from drumsweep.orchestrator import driver

    def refuse(*args, **kwargs):
        raise AssertionError("the sweep started")

    monkeypatch.setattr(driver, "sweep", refuse)


def sweep_refused(tmp_path, capsys, spec, *needles, extra=()):
    """``drumsweep sweep SPEC -o out.nc`` is refused with ``needles`` and writes nothing."""
    before = listing(tmp_path)
    rc = main(["sweep", str(spec), "-o", str(tmp_path / "out.nc"), "--quiet", *extra])
    assert_refused(rc, capsys.readouterr().err, *needles)
    assert listing(tmp_path) == before


# ------------------------------------------------------------- specs nested past the stack
def nested(kind: str, depth: int) -> str:
    if kind == "arrays":
        return "[" * depth + "]" * depth
    return "{a = " * depth + "1" + "}" * depth


@pytest.mark.parametrize("kind, depth", [("arrays", 100_000), ("inline tables", 5000),
                                         ("arrays", MAX_SPEC_NESTING)])
def test_deeply_nested_spec(kind, depth, tmp_path, capsys, no_sweep):
    """Past the parser's recursion (a RecursionError before) or just past the limit: the
    same line; the file's table is a level, so ``depth`` levels in a key is one too many."""
    spec = tmp_path / "deep.toml"
    spec.write_text(TINY_TOML.replace('name = "tiny"', f"name = {nested(kind, depth)}"))
    sweep_refused(tmp_path, capsys, spec, str(spec),
                  f"nested more than {MAX_SPEC_NESTING} levels deep")


def test_deeply_nested_dict_spec():
    deep: dict = {}
    inner = deep
    for _ in range(100_000):
        inner["a"] = {}
        inner = inner["a"]
    with pytest.raises(SpecError, match=f"<dict>: tables and lists nested more than "
                                        f"{MAX_SPEC_NESTING} levels deep"):
        load_spec(deep)


# --------------------------------------------- specs that are not regular files, or huge
def test_spec_that_is_not_a_regular_file(tmp_path, capsys, no_sweep):
    os.symlink("loop.toml", tmp_path / "loop.toml")
    (tmp_path / "folder.toml").mkdir()
    for spec, words in [("/dev/zero", "is a character device; allowed a regular file"),
                        (tmp_path / "folder.toml", "is a folder; allowed a regular file"),
                        (tmp_path / "loop.toml", "is a symbolic link that loops"),
                        (tmp_path / "missing.toml", "does not exist")]:
        sweep_refused(tmp_path, capsys, spec, f"{spec}: the sweep specification", words)


def test_huge_spec_is_refused_before_it_is_read(tmp_path, capsys, no_sweep):
    sparse = tmp_path / "sparse.toml"
    with open(sparse, "wb") as fh:
        fh.truncate(2**34)  # 16 GiB of holes: reading it would fill the memory
    sweep_refused(tmp_path, capsys, sparse, str(sparse),
                  f"has {2**34} bytes; allowed at most {MAX_SPEC_BYTES}")
    over = tmp_path / "over.toml"
    over.write_text(TINY_TOML + "#" * (MAX_SPEC_BYTES - len(TINY_TOML)) + "\n")
    sweep_refused(tmp_path, capsys, over, str(over), f"has {MAX_SPEC_BYTES + 1} bytes")
    at_limit = tmp_path / "at_limit.toml"
    at_limit.write_text(TINY_TOML + "#" * (MAX_SPEC_BYTES - len(TINY_TOML) - 1) + "\n")
    assert load_spec(at_limit).n_runs == 12


def test_spec_newlines_are_read_as_before(tmp_path):
    """CRLF line ends read as LF, as a file opened in text mode gives them."""
    crlf = tmp_path / "crlf.toml"
    crlf.write_bytes(TINY_TOML.replace("\n", "\r\n").encode())
    spec = load_spec(crlf)
    assert spec.text == TINY_TOML and spec.n_runs == 12


@pytest.mark.parametrize("argv", [["sweep", "{fifo}", "-o", "{dir}/out.nc"],
                                  ["plot", "bed", "{fifo}", "-o", "{dir}/bed.png"],
                                  ["refine", "{fifo}", "--budget", "2"]],
                         ids=["sweep", "plot", "refine"])
def test_fifo_input_is_refused_without_blocking(argv, tmp_path):
    """A FIFO is refused before it is opened (reading one blocked for ever); in a
    subprocess, whose timeout turns a hang into a failure."""
    fifo = tmp_path / "in.fifo"
    os.mkfifo(fifo)
    before = listing(tmp_path)
    args = [a.format(fifo=fifo, dir=tmp_path) for a in argv]
    res = subprocess.run(command(*args), capture_output=True, text=True, timeout=180,
                         check=False)
    assert_refused(res.returncode, res.stderr, str(fifo), "is a FIFO (named pipe); allowed a "
                                                           "regular file")
    assert listing(tmp_path) == before


@pytest.mark.parametrize("figure", ["bed", "beds"])
def test_plot_input_that_is_a_device(figure, tmp_path, capsys):
    rc = main(["plot", figure, "/dev/zero", "-o", str(tmp_path / "x.png")])
    assert_refused(rc, capsys.readouterr().err, "/dev/zero: the input file is a character device")
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------- a netCDF file given as the spec
def test_binary_spec_says_it_is_not_toml(tmp_path, capsys, no_sweep):
    data = xr.Dataset({"x": ("t", np.arange(3.0))})
    data.to_netcdf(tmp_path / "run.nc", format="NETCDF4")
    data.to_netcdf(tmp_path / "classic.nc", format="NETCDF3_CLASSIC")
    (tmp_path / "image.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    for name, words in [("run.nc", "is a netCDF file; allowed a TOML text file"),
                        ("classic.nc", "is a netCDF file; allowed a TOML text file"),
                        ("image.png", "is not UTF-8 text (byte 0x89 at offset 0)")]:
        sweep_refused(tmp_path, capsys, tmp_path / name,
                      f"{tmp_path / name}: the sweep specification", words)


# ----------------------------------------- plots of netCDF files that are not drumsweep's
R, THETA = np.linspace(0.05, 0.95, 4), np.linspace(0.1, 6.2, 8)
BED_ATTRS = {"H_over_R": 0.3, "L_over_R": 0.95, "param_beta_small_deg": 30.0}


def run_like(**attrs) -> xr.Dataset:
    """A run's bed on (r, theta) and ``attrs``."""
    return xr.Dataset({"bed": (("r", "theta"), np.full((4, 8), 0.5))},
                      coords={"r": R, "theta": THETA}, attrs=attrs)


def sweep_like(**variables) -> xr.Dataset:
    """A 2 x 2 sweep with beds but none of a run's attributes, plus ``variables`` on run."""
    n = 4
    data = {"bed": (("run", "r", "theta"), np.full((n, 4, 8), 0.5)),
            "status": ("run", np.full(n, "ok", dtype=object))}
    data.update({k: ("run", v) for k, v in variables.items()})
    return xr.Dataset(data, coords={"run": np.arange(n), "r": R, "theta": THETA,
                                    "omega_rpm": ("run", [0.5, 0.5, 1.0, 1.0]),
                                    "fill": ("run", [0.3, 0.5, 0.3, 0.5])},
                      attrs={"sweep_axes": json.dumps([["omega_rpm"], ["fill"]])})


FOREIGN = xr.Dataset({"x": ("t", np.arange(3.0))})
FOREIGN_PLOTS = {
    "bed of a run without its angle": (["bed"], run_like(H_over_R=0.3, L_over_R=0.95),
                                       ("not a drumsweep run", "no param_beta_small_deg")),
    "bed of a foreign file": (["bed"], FOREIGN, ("no bed to draw",)),
    "series of a foreign file": (["series"], FOREIGN, ("no time series q_mid",)),
    "bed --run of a foreign file": (["bed", "--run", "0"], FOREIGN,
                                    ("is not a sweep's file (no attribute sweep_axes)",)),
    "beds of a sweep without a run's attributes": (
        ["beds"], sweep_like(), ("no H_over_R, L_over_R, param_beta_small_deg",)),
    "beds of a foreign file": (["beds"], FOREIGN, ("no attribute sweep_axes",)),
    "regime of a sweep without regimes": (["regime"], sweep_like(), ("has no regime",)),
}


@pytest.mark.parametrize("case", sorted(FOREIGN_PLOTS))
def test_plot_of_a_file_that_is_not_a_drumsweep_file(case, tmp_path, capsys):
    figure, data, needles = FOREIGN_PLOTS[case]
    path = tmp_path / "other.nc"
    data.to_netcdf(path)
    before = listing(tmp_path)
    rc = main(["plot", figure[0], str(path), *figure[1:], "-o", str(tmp_path / "x.png")])
    assert_refused(rc, capsys.readouterr().err, str(path), *needles)
    assert listing(tmp_path) == before


@pytest.mark.parametrize("dpi", ["1e308", "100000", "2001", "9.99", "nan", "inf", "-1"])
def test_plot_dpi_out_of_range(dpi, tmp_path, capsys):
    path = tmp_path / "run.nc"
    run_like(**BED_ATTRS).to_netcdf(path)
    before = listing(tmp_path)
    rc = main(["plot", "bed", str(path), "-o", str(tmp_path / "bed.png"), "--dpi", dpi])
    assert_refused(rc, capsys.readouterr().err, "dpi=", "is invalid: allowed 10 to 2000")
    assert listing(tmp_path) == before
    # the same file is drawn at the lowest resolution allowed
    assert main(["plot", "bed", str(path), "-o", str(tmp_path / "bed.png"), "--dpi", "10"]) == 0
    assert (tmp_path / "bed.png").stat().st_size > 0


# ------------------------------------------------------------------ refine's arguments
def small_sweep(path) -> None:
    """A finished 3 x 3 sweep file of two regimes (no spec: a refinement that got past its
    checks would fail later, with another message)."""
    o, f = np.meshgrid([0.5, 1.0, 1.5], [0.2, 0.5, 0.8], indexing="ij")
    o, f = o.ravel(), f.ravel()
    regime = np.where(f > 0.2 + 0.2 * o, "streaks", "none").astype(object)
    n = len(o)
    xr.Dataset(
        {"regime": ("run", regime), "status": ("run", np.full(n, "ok", dtype=object)),
         "message": ("run", np.full(n, "", dtype=object)),
         "streak_index": ("run", np.where(regime == "streaks", 0.5, 0.0))},
        coords={"run": np.arange(n), "omega_rpm": ("run", o), "fill": ("run", f),
                "on_grid": ("run", np.ones(n, dtype=np.int8))},
        attrs={"sweep_axes": json.dumps([["omega_rpm"], ["fill"]])}).to_netcdf(path)


@pytest.mark.parametrize("argv, needles", [
    (["--label", "message"], ("label='message' is invalid: allowed regime or a numeric result",
                              "streak_index")),
    (["--label", "status"], ("label='status' is invalid",)),
    (["--label", "omega_rpm"], ("label='omega_rpm' is invalid",)),
    (["--label", "streak_index", "--threshold", "nan"],
     ("threshold=nan is invalid: allowed a finite number",)),
    (["--threshold", "inf"], ("threshold=inf is invalid: allowed a finite number",)),
    (["--threshold=-inf"], ("threshold=-inf is invalid",)),
])
def test_refine_arguments_refused_before_anything_is_written(argv, needles, tmp_path, capsys):
    path = tmp_path / "s.nc"
    small_sweep(path)
    before = listing(tmp_path)
    rc = main(["refine", str(path), "--budget", "2", "--workers", "1", "--quiet", *argv])
    assert_refused(rc, capsys.readouterr().err, str(path), *needles)
    assert listing(tmp_path) == before  # the file as it was, no parts folder


# ------------------------------------------------------------ an output link that loops
@pytest.mark.parametrize("links", [{"self.nc": "self.nc"}, {"a.nc": "b.nc", "b.nc": "a.nc"}],
                         ids=["itself", "a loop of two"])
@pytest.mark.parametrize("cmd", ["run", "sweep", "plot"])
def test_output_link_that_loops(cmd, links, tmp_path, capsys, monkeypatch, no_sweep):
    import drumsweep

    monkeypatch.setattr(drumsweep, "run", lambda *a, **k: pytest.fail("the model ran"))
    monkeypatch.chdir(tmp_path)
    for name, target in links.items():
        os.symlink(target, name)
    out = next(iter(links))
    argv = {"run": ["run", "-o", out, "--revolutions", "0.1", "--quiet"],
            "sweep": ["sweep", "tiny.toml", "-o", out, "--quiet"],
            "plot": ["plot", "bed", "run.nc", "-o", out]}[cmd]
    (tmp_path / "tiny.toml").write_text(TINY_TOML)
    run_like(**BED_ATTRS).to_netcdf(tmp_path / "run.nc")
    before = listing(tmp_path)
    assert_refused(main(argv), capsys.readouterr().err, f"output {out!r} is invalid: it is a "
                                                        "symbolic link that loops")
    assert listing(tmp_path) == before  # the links as they were


# --------------------------------------------------------------- a grid far too large
HUGE = """\
scene = "core"
revolutions = 0.5
[params]
n_x = 32
n_theta = 128
[axes]
omega_rpm = {start = 0.5, stop = 2.0, num = 1000}
fill = {start = 0.3, stop = 0.6, num = 1000}
"""


@pytest.mark.parametrize("extra, limit", [(["--max-runs", "100"], 100), ([], 100_000)])
def test_huge_grid_is_refused_from_its_axes(extra, limit, tmp_path, capsys, monkeypatch,
                                            no_sweep):
    """10^6 runs are counted from the axes: no run is planned (about 0.1 ms each, which took
    minutes) before the count is refused."""
    from drumsweep.orchestrator import spec as spec_module

    planned = []
    monkeypatch.setattr(spec_module.SweepSpec, "plan", lambda *a, **k: planned.append(a))
    path = tmp_path / "huge.toml"
    path.write_text(HUGE)
    sweep_refused(tmp_path, capsys, path, str(path), "1000000 runs (1000 omega_rpm x 1000 fill)",
                  f"more than max_runs = {limit}", "--max-runs 1000000", extra=extra)
    assert planned == []
    with pytest.raises(SpecError, match="1000000 runs"):
        load_spec(path, max_runs=100)
    assert planned == []


# ------------------------------------------------- [plot] checked when the spec is loaded
BAD_PLOTS = {
    "sel value not on the axis": ('[plot.sel]\nsize_ratio = 0.9\n',
                                  ("'plot.sel.size_ratio'", "size_ratio=0.9 is invalid",
                                   "allowed one of 0.3333, 0.6667")),
    "sel name not an axis": ('[plot.sel]\nbogus = 1.0\n',
                             ("'plot.sel.bogus'", "not an axis; axes are omega_rpm, fill")),
    "sel text on a numeric axis": ('[plot.sel]\nsize_ratio = "big"\n',
                                   ("'plot.sel.size_ratio'", "allowed a number")),
    "sel of a drawn axis": ('[plot.sel]\nfill = 0.5\n',
                            ("'plot.sel.fill'", "drawn by plot.y and cannot be fixed")),
    "facet drawn twice": ('facet = "fill"\n', ("'plot.facet'", "plot.y draws it")),
}


@pytest.mark.parametrize("case", sorted(BAD_PLOTS))
def test_bad_plot_table_is_refused_before_the_first_run(case, tmp_path, capsys, no_sweep):
    text, needles = BAD_PLOTS[case]
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_TOML.replace('facet = "size_ratio"\n', text))
    sweep_refused(tmp_path, capsys, spec, str(spec), *needles)


def test_plot_of_zipped_axes_is_refused(tmp_path, capsys, no_sweep):
    spec = tmp_path / "zipped.toml"
    spec.write_text(TINY_TOML.replace('size_ratio = [0.3333333333333333, 0.6666666666666666]',
                                      'size_ratio = [0.3333333333333333, 0.6666666666666666, 0.5]')
                    .replace('[params]', 'zip = [["fill", "size_ratio"]]\n[params]')
                    .replace('facet = "size_ratio"', 'facet = "omega_rpm"')
                    .replace('y = "fill"', 'y = "size_ratio"')
                    .replace('x = "omega_rpm"', 'x = "fill"'))
    sweep_refused(tmp_path, capsys, spec, "'plot.y'", "plot.x draws its zip group")


def test_good_plot_selections_load():
    """A value near an axis value, or one only a scattered point has, is a selection."""
    from sweep_helpers import tiny_spec

    axes = {"omega_rpm": [0.75, 1.5], "fill": [0.4, 0.6], "size_ratio": [0.3333, 0.4]}
    near = load_spec(tiny_spec(axes=axes, plot={"x": "omega_rpm", "y": "fill",
                                                "sel": {"size_ratio": 0.34}}))
    assert near.plot["sel"] == {"size_ratio": 0.34}
    points = tiny_spec(axes=axes, plot={"x": "omega_rpm", "y": "fill", "sel": {"size_ratio": 0.6}},
                       points={"omega_rpm": [0.75], "fill": [0.4], "size_ratio": [0.6]})
    assert load_spec(points).n_points == 1
    with pytest.raises(SpecError, match="size_ratio=0.6 is invalid"):
        load_spec({k: v for k, v in points.items() if k != "points"})
