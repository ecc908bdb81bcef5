"""Single-run speed of the engine: compiled time loop vs the NumPy specification.

Run from the repository root:  python -m benchmarks.core [--repeats 5]

Times (after compilation; medians of repeats, all in this one process):
- a 5-revolution ``core`` run at the default resolution, compiled;
- the same run with the NumPy reference step (tests/naive.py), same grid and steps;
- what a scene saves: ``pure`` (no species, no bed) vs ``mixed`` (species + bed);
- the kernel's cost per cell and step;
- the CFL-adaptive step against the paper's fixed step at equal error;
- what recording costs: the final state only, the default, everything.
Prints a table and writes the section between the markers in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

from drumsweep.presets import PRESETS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from drumsweep import Params, make_scene, run  # noqa: E402
from drumsweep.kernels.layout import DIAG_STEPS, SCHEME_IDS  # noqa: E402
from drumsweep.kernels.schemes import STAGES  # noqa: E402
from drumsweep.state import initial_state  # noqa: E402

from benchmarks._report import publish  # noqa: E402


def time_kernel(p: Params, scene: str, revolutions: float, repeats: int) -> tuple[float, int]:
    """Median wall time of the compiled time loop alone (initial state built outside)."""
    sc = make_scene(scene)
    n = int(round(revolutions * p.n_theta))
    times, steps = [], 0
    for _ in range(repeats):
        st, _ = initial_state(p, sc)
        s0 = st.diag[DIAG_STEPS]
        t = time.perf_counter()
        st.integrate(n)
        times.append(time.perf_counter() - t)
        steps = int(st.diag[DIAG_STEPS] - s0)
    return statistics.median(times), steps


def time_pair(pa: Params, pb: Params, scene: str, revolutions: float,
              repeats: int) -> tuple[float, int, float, int, float]:
    """``time_kernel`` of two settings run alternately (ABAB...), so that both see the
    same load of a shared machine: medians and step counts of each, and the median of
    the per-pair ratios b / a."""
    ta, tb, ratios = [], [], []
    steps = [0, 0]
    for _ in range(repeats):
        t1, steps[0] = time_kernel(pa, scene, revolutions, 1)
        t2, steps[1] = time_kernel(pb, scene, revolutions, 1)
        ta.append(t1)
        tb.append(t2)
        ratios.append(t2 / t1)
    return (statistics.median(ta), steps[0], statistics.median(tb), steps[1],
            statistics.median(ratios))


def stage_ns(t: float, steps: int, p: Params) -> float:
    """Time per layer cell and Runge-Kutta stage [ns]."""
    return t / (steps * STAGES[SCHEME_IDS[p.scheme]] * p.n_x) * 1e9


def setting_text(p: Params) -> str:
    return f"{p.scheme}, n_x {p.n_x}, n_theta {p.n_theta}, cfl {p.cfl:g}"


def time_numpy(p: Params, scene: str, revolutions: float, repeats: int) -> float:
    from naive import naive_integrate

    sc = make_scene(scene)
    n = int(round(revolutions * p.n_theta))
    times = []
    for _ in range(repeats):
        st, _ = initial_state(p, sc)
        t = time.perf_counter()
        naive_integrate(st, n)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def errors(p: Params, fine=None) -> tuple[float, float]:
    """Errors at setting ``p``: steady pure layer vs the scipy ODE (rel. L2 over
    |x| <= 0.9 L) and the Fig. 10 q_mid series vs an n_x = 1600 run (rel. L2)."""
    from reference import steady_profile

    ds = run(p, "pure", 0.05, progress=False)
    x = ds.x.values * p.R
    m = np.abs(x) <= 0.9 * ds.attrs["L_over_R"] * p.R
    ref = steady_profile(p, x[m])
    e_steady = float(np.linalg.norm(ds.delta.values[m] * p.R - ref) / np.linalg.norm(ref))
    if fine is None:
        fine = fine_reference(p)
    coarse = run(p, "core_streak", 0.6, snapshot_every_rev=None, progress=False)
    a, b = coarse.q_mid.values, fine.q_mid.values
    e_trans = float(np.linalg.norm(a - b) / np.linalg.norm(b))
    return e_steady, e_trans


def fine_reference(p: Params):
    return run(p.replace(n_x=1600), "core_streak", 0.6, snapshot_every_rev=None, progress=False)


def recording(p: Params, rev: float, repeats: int) -> list[tuple[str, float, float]]:
    """run() wall time and dataset size for what is recorded (same run, same steps)."""
    cases = [
        ("final state only (series every 5 rev, no snapshots)", 5.0, None),
        ("default (series every 0.005 rev, a bed snapshot every rev)", None, 1.0),
        ("everything (series every bed update, a snapshot every 0.05 rev)", 1 / p.n_theta, 0.05),
    ]
    out = []
    for name, rec, snap in cases:
        times, size = [], 0
        for _ in range(repeats):
            t = time.perf_counter()
            ds = run(p, "core", rev, record_every_rev=rec, snapshot_every_rev=snap, progress=False)
            times.append(time.perf_counter() - t)
            size = ds.nbytes
        out.append((name, statistics.median(times), size / 1e6))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--numpy-repeats", type=int, default=1)
    ap.add_argument("--revolutions", type=float, default=5.0)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    p = Params()
    rev = args.revolutions
    run(p.replace(n_x=32, n_theta=128), "core", 0.125)  # compile (or load the cache)
    run(p.replace(n_x=32, n_theta=128), "pure", 0.125)

    t_full = []
    for _ in range(args.repeats):
        ds = run(p, "core", rev, snapshot_every_rev=1.0, progress=False)
        t_full.append(ds.attrs["wall_time"] + ds.attrs["init_time"])
    t_core, steps = time_kernel(p, "core", rev, args.repeats)
    t_mixed, _ = time_kernel(p, "mixed", rev, args.repeats)
    t_pure, steps_pure = time_kernel(p, "pure", rev, args.repeats)
    pm = p.replace(model="moving")
    t_mov, steps_mov = time_kernel(pm, "core", rev, args.repeats)
    pf = p.replace(dt_policy="fixed")
    t_fix, steps_fix = time_kernel(pf, "core", rev, args.repeats)
    t_fix_mov, _ = time_kernel(pf.replace(model="moving"), "core", rev, args.repeats)
    # the hydrostatic layer against the paper's, interleaved (the ratio, not either time,
    # is what issue 10 asks about)
    ph = p.replace(layer_model="hydrostatic")
    t_pap, _, t_hyd, steps_hyd, r_hyd = time_pair(p, ph, "core", rev, args.repeats)
    t_pap_mov, steps_pap_mov, t_hyd_mov, steps_hyd_mov, r_hyd_mov = time_pair(
        pm, ph.replace(model="moving"), "core", rev, args.repeats)
    # the MUSCL schemes and the sweep default (drumsweep/presets.py, "map"), moving interface
    pmu = p.replace(scheme="muscl")
    t_mu, steps_mu = time_kernel(pmu, "core", rev, args.repeats)
    t_mu_mov, steps_mu_mov = time_kernel(pmu.replace(model="moving"), "core", rev, args.repeats)
    pm4 = pm.replace(scheme="muscl4")
    t_m4_mov, steps_m4_mov = time_kernel(pm4, "core", rev, args.repeats)
    pmap = pm.replace(**PRESETS["map"])
    t_map, steps_map = time_kernel(pmap, "core", rev, args.repeats)
    t_np = time_numpy(p, "core", rev, args.numpy_repeats)
    ns_cell = t_core / (steps * p.n_x) * 1e9
    fine = fine_reference(p)
    e_steady, e_trans = errors(p, fine)
    e_steady_fix, e_trans_fix = errors(pf, fine)
    rec_rows = recording(p, rev, args.repeats)
    rows = [
        ("core, 5 rev, time loop (compiled)", f"{t_core:.3f} s", f"{steps} steps, {ns_cell:.1f} ns per cell-step"),
        ("core, 5 rev, run() incl. initial relaxation and output", f"{statistics.median(t_full):.3f} s", ""),
        ("core, 5 rev, NumPy reference step (tests/naive.py)", f"{t_np:.2f} s", f"ratio {t_np / t_core:.0f}x"),
        ("mixed (species + bed), 5 rev", f"{t_mixed:.3f} s", ""),
        ("pure (no species, no bed), 5 rev", f"{t_pure:.3f} s",
         f"{steps_pure} steps; saves {100 * (1 - t_pure / t_mixed * steps / max(steps_pure, 1)):.0f} % per step vs mixed"),
        ("core, 5 rev, moving interface (f_c track)", f"{t_mov:.3f} s",
         f"{steps_mov} steps: {100 * (t_mov / t_core - 1):+.0f} % vs static in all, "
         f"{100 * (t_mov / steps_mov / (t_core / steps) - 1):+.0f} % per step"),
        ("core, 5 rev, static, paper's fixed dt = 1e-4/omega", f"{t_fix:.3f} s", f"{steps_fix} steps"),
        ("core, 5 rev, moving, paper's fixed dt", f"{t_fix_mov:.3f} s",
         f"{100 * (t_fix_mov / t_fix - 1):+.0f} % vs static at equal steps"),
        ("core, 5 rev, hydrostatic layer (static interface)", f"{t_hyd:.3f} s",
         f"{steps_hyd} steps: {r_hyd:.2f}x the paper's equations (interleaved, "
         f"median of the pairs), {t_hyd / steps_hyd / (t_pap / steps):.2f}x per step"),
        ("core, 5 rev, hydrostatic layer (moving interface)", f"{t_hyd_mov:.3f} s",
         f"{steps_hyd_mov} steps (paper {steps_pap_mov}): {r_hyd_mov:.2f}x the paper's "
         f"equations, {t_hyd_mov / steps_hyd_mov / (t_pap_mov / steps_pap_mov):.2f}x per step"),
        ("core, 5 rev, MUSCL (2 stages, cfl 0.5)", f"{t_mu:.3f} s",
         f"{steps_mu} steps, {stage_ns(t_mu, steps_mu, pmu):.1f} ns per cell and stage"),
        ("core, 5 rev, MUSCL, moving interface", f"{t_mu_mov:.3f} s",
         f"{steps_mu_mov} steps, {stage_ns(t_mu_mov, steps_mu_mov, pmu):.1f} ns per cell and "
         "stage"),
        ("core, 5 rev, muscl4 (4 stages, cfl 1.35), moving interface", f"{t_m4_mov:.3f} s",
         (f"{steps_m4_mov} steps, {stage_ns(t_m4_mov, steps_m4_mov, pm4):.1f} ns per cell and "
          f"stage; {t_mu_mov / t_m4_mov:.2f}x faster than MUSCL")),
        (f"core, 5 rev, sweep default ({setting_text(pmap)}), moving interface",
         f"{t_map:.3f} s", f"{steps_map} steps"),
    ]
    header = (
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"one core. Defaults: n_x={p.n_x}, n_r={p.n_r}, n_theta={p.n_theta}, dt_policy={p.dt_policy}, "
        f"cfl={p.cfl}, scheme={p.scheme}. Medians of {args.repeats} repeats (NumPy: {args.numpy_repeats}) "
        "measured in one run of `python -m benchmarks.core`.\n\n"
        f"Error at this setting: steady pure layer {100 * e_steady:.2f} % (relative L2 of delta(x) "
        "over |x| <= 0.9 L against the scipy ODE reference); transient "
        f"{100 * e_trans:.2f} % (relative L2 of the q_mid series of the Fig. 10 streak pass, "
        "0.6 rev, against the same run at n_x = 1600; that fine run carries roll waves, so "
        "this is a difference, not a converged error: see the work_precision section).\n\n"
        "The NumPy reference is tests/naive.py, the executable specification: its layer step "
        "is whole-array NumPy, its bed exchange loops over rings in Python; "
        "an earlier NumPy version with a vectorised bed feed measured 110x."
    )
    lines = [header, "", "| case | time | note |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    lines += [
        "",
        "**CFL-adaptive vs fixed time step at equal error** (static `core`, n_x = 200; errors "
        "as above):",
        "",
        "| time step | steady | transient | 5 rev | steps |",
        "|---|---|---|---|---|",
        f"| cfl {p.cfl} (default) | {100 * e_steady:.2f} % | {100 * e_trans:.2f} % | "
        f"{t_core:.3f} s | {steps} |",
        f"| paper's fixed dt = 1e-4/omega | {100 * e_steady_fix:.2f} % | {100 * e_trans_fix:.2f} % | "
        f"{t_fix:.3f} s | {steps_fix} |",
        "",
        f"The adaptive step is {t_fix / t_core:.1f}x cheaper at the same steady error (the steady "
        "state does not depend on dt) and a transient difference from the fine run that is "
        + ("no larger" if e_trans <= e_trans_fix else
           f"{e_trans / e_trans_fix:.2f}x larger")
        + ": the transient is limited by the grid and the roll waves, not by dt (the smaller "
        "fixed step damps the roll waves less; the filtered measure of the work_precision "
        "section puts both on the same floor).",
        "",
        "**Recording only what is asked for** (`run(Params(), 'core', 5)` including the initial "
        "relaxation and building the dataset, medians):",
        "",
        "| recorded | run() | dataset |",
        "|---|---|---|",
    ]
    lines += [f"| {a} | {b:.3f} s | {c:.1f} MB |" for a, b, c in rec_rows]
    lines += [
        "",
        f"Recording everything costs {rec_rows[2][1] / rec_rows[1][1]:.2f}x the default and "
        f"{rec_rows[2][2] / rec_rows[1][2]:.0f}x the memory; the series is cheap (sampled at "
        "the end of a bed update, a few sums over the layer), the snapshots are not "
        "(each images the whole bed, see the costs section).",
    ]
    text = "\n".join(lines)
    publish("core", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
