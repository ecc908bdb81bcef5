"""What importing drumsweep loads: the command line answers --help, --version and a refused
spec without numba, xarray, pandas or dask; the package's names import on first use; no
module imports itself back through others, nor another module's private name."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import textwrap

import pytest

import drumsweep

HEAVY = ("numba", "xarray", "pandas", "dask", "distributed", "netCDF4", "matplotlib")

BIG = """\
name = "big"
scene = "core"
revolutions = 1.0
[params]
model = "moving"
[axes]
omega_rpm = {start = 0.5, stop = 3.0, num = 100}
fill = {start = 0.3, stop = 0.7, num = 100}
delta_m = {start = 0.005, stop = 0.02, num = 100}
"""
SMALL = 'scene = "core"\nrevolutions = 1.0\n[axes]\n'

#: argv, exit status, what the one error line holds (None: no error line)
COMMANDS = [
    (["--version"], 0, None),
    (["--help"], 0, None),
    (["run", "--help"], 0, None),
    (["sweep", "--help"], 0, None),
    (["refine", "--help"], 0, None),
    (["plot", "--help"], 0, None),
    *[(["plot", kind, "--help"], 0, None)
      for kind in ("bed", "series", "regime", "beds", "probability")],
    (["sweep", "big.toml", "--max-runs", "100"], 2,
     "big.toml: 1000000 runs (100 omega_rpm x 100 fill x 100 delta_m) are more than "
     "max_runs = 100"),
    (["sweep", "unknown.toml"], 2, "unknown.toml: key 'bogus': unknown key"),
    (["sweep", "axis.toml"], 2, "axis.toml: key 'axes.fill': fill=1.4 is invalid"),
    (["sweep", "missing.toml"], 2, "missing.toml: the sweep specification does not exist"),
]

#: runs each argv through drumsweep.cli.main in one process, printing after each one its
#: exit status, its stderr and the heavy modules loaded so far
CHILD = textwrap.dedent("""
    import contextlib, io, json, sys

    from drumsweep.cli import main

    for argv in json.loads(sys.argv[1]):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(argv)
        heavy = sorted(m for m in json.loads(sys.argv[2]) if m in sys.modules)
        print(json.dumps({"rc": rc, "err": err.getvalue(), "heavy": heavy}))
""")


def test_the_command_line_answers_without_the_heavy_libraries(tmp_path):
    (tmp_path / "big.toml").write_text(BIG)
    (tmp_path / "unknown.toml").write_text(SMALL.replace("[axes]", "bogus = 3\n[axes]")
                                           + "fill = [0.3, 0.4]\n")
    (tmp_path / "axis.toml").write_text(SMALL + "fill = [0.3, 1.4]\n")
    argvs = [argv for argv, _, _ in COMMANDS]
    res = subprocess.run([sys.executable, "-c", CHILD, json.dumps(argvs), json.dumps(HEAVY)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    reports = [json.loads(line) for line in res.stdout.splitlines()]
    assert len(reports) == len(COMMANDS)
    for (argv, rc, needle), got in zip(COMMANDS, reports):
        assert got["heavy"] == [], (argv, got)
        assert got["rc"] == rc, (argv, got)
        if needle is None:
            assert got["err"] == "", (argv, got)
        else:
            lines = got["err"].splitlines()
            assert len(lines) == 1 and lines[0].startswith("drumsweep: error: "), (argv, got)
            assert needle in lines[0], (argv, got)


def test_the_package_imports_its_names_on_first_use():
    code = textwrap.dedent("""
        import json, sys
        import drumsweep
        heavy = lambda: sorted(m for m in json.loads(sys.argv[1]) if m in sys.modules)
        seen = [heavy()]
        p = drumsweep.Params(fill=0.4)
        seen.append(heavy())
        from drumsweep import RunError, SCENE_NAMES, make_scene
        seen.append(heavy())
        from drumsweep import run
        seen.append(heavy())
        from drumsweep.orchestrator.refine import slice_of
        import drumsweep.orchestrator as orchestrator
        names = {n: getattr(drumsweep, n).__module__ for n in ("run", "sweep", "open", "refine")}
        print(json.dumps({"seen": seen, "dir": sorted(set(drumsweep.__all__) - set(dir(drumsweep))),
                          "names": names, "refine": orchestrator.refine is drumsweep.refine}))
    """)
    res = subprocess.run([sys.executable, "-c", code, json.dumps(HEAVY)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    assert got["seen"][:3] == [[], [], []]  # Params, scenes and RunError load no kernels
    # the run code loads the kernels, not xarray (a sweep's workers never build a dataset)
    assert "numba" in got["seen"][3] and "xarray" not in got["seen"][3]
    assert got["dir"] == []
    assert got["names"] == {"run": "drumsweep.runner", "sweep": "drumsweep.orchestrator.driver",
                            "open": "drumsweep.orchestrator.reading",
                            "refine": "drumsweep.orchestrator.refine"}
    # the function, also once the module of that name was imported first
    assert got["refine"] is True
    with pytest.raises(AttributeError, match="has no attribute 'bogus'"):
        drumsweep.bogus  # noqa: B018


def _imports() -> dict[str, list[tuple[str, str]]]:
    """Every drumsweep module's imports of drumsweep, those inside functions too (not under
    ``if TYPE_CHECKING:``): ``{module: [(imported module, name or "")]}``."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(drumsweep.__file__)))
    modules = {}
    for folder, _, files in os.walk(os.path.dirname(drumsweep.__file__)):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(folder, f)
                name = os.path.relpath(path, root)[:-3].replace(os.sep, ".")
                modules[name.removesuffix(".__init__")] = (path, name.endswith(".__init__"))
    out: dict[str, list[tuple[str, str]]] = {}
    for name, (path, is_package) in modules.items():
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read())
        typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                       and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
        found = []
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                found += [(a.name, "") for a in node.names if a.name in modules]
            elif isinstance(node, ast.ImportFrom):
                base = name.split(".")[: len(name.split(".")) - node.level + is_package]
                target = (".".join(base + ([node.module] if node.module else [])) if node.level
                          else node.module)
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in modules:
                        found.append((sub, ""))
                    elif target in modules:
                        found.append((target, a.name))
        out[name] = found
    return out


def test_no_import_cycle_nor_private_import():
    imports = _imports()
    graph = {m: {t for t, _ in found} for m, found in imports.items()}

    def reaches(start: str, goal: str) -> bool:
        todo, seen = list(graph[start]), set()
        while todo:
            m = todo.pop()
            if m == goal:
                return True
            if m not in seen:
                seen.add(m)
                todo.extend(graph[m])
        return False

    assert [m for m in graph if reaches(m, m)] == []
    private = [(m, t, n) for m, found in imports.items() for t, n in found
               if n.startswith("_") and not n.startswith("__")]
    assert private == []


def test_a_workers_batch_loads_no_xarray():
    """A sweep's worker runs its batches without xarray or pandas (what builds a dataset
    imports them): a worker process starts on about half a second less of imports."""
    code = textwrap.dedent("""
        import sys
        from drumsweep.orchestrator import worker
        from drumsweep.orchestrator.schema import layout_of
        from drumsweep.orchestrator.spec import load_spec
        spec = load_spec(None)
        lay = layout_of(spec)
        res = worker.run_batch([0], [spec.params(0)], spec.run_kwargs(), lay.variables, lay.sizes)
        print(res.statuses[0], sorted(m for m in ("xarray", "pandas") if m in sys.modules))
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["ok", "[]"]
