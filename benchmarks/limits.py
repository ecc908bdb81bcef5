"""Against the physical limit and against what a user would do instead.

Run from the repository root:  python -m benchmarks.limits [--repeats 7] [--no-write]

1. Floating-point operations per cell and layer step, counted from the kernel
   source (``FLOPS`` below: +, -, *, / and sqrt count one each; min, max,
   compares and selects count nothing; loop-invariant products are hoisted by
   the compiler and not counted), for the static-interface upwind step with
   species, the default setting.
2. The achieved rate on one core: the layer step alone (``upwind_fluxes`` +
   ``upwind_update`` in a compiled loop) and the whole time loop of a 5-rev
   ``core`` run (which also does the bed work, not counted as flops).
3. The machine's peak: from the clock in /proc/cpuinfo and the FP pipes of the
   core (scalar: one double per pipe and cycle; SIMD: the pipes' width), and
   measured with compiled micro-loops (a vectorised Horner polynomial for
   add/multiply, vectorised division and square root for the two slow units).
4. The divider/square-root bound: the step's divisions and square roots at the
   measured per-element cost, against the measured step.
5. A published DEM simulation of a rotating drum (quoted, not run) against a
   drumsweep run.
Prints the tables and writes them into docs/benchmarks.md (section ``limits``).
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time

import numpy as np
from numba import njit

from benchmarks._report import median_time, publish
from drumsweep import Params, make_scene
from drumsweep.kernels import layer, muscl
from drumsweep.kernels.layout import DIAG_STEPS, U_C, U_DELTA, U_Q, W_DEP_SMALL
from drumsweep.state import initial_state

# Operations per cell and layer step, counted by hand from drumsweep/kernels/layer.py and
# closure.py (species branch, upwind; recount when those kernels change).
# name: (flops, of which divisions, of which square roots, what it is)
FLOPS = {
    "upwind_fluxes, closure loop": (37, 1, 1,
                                    "B = delta - C (1), delta^2 P (6), delta^3 M (12), "
                                    "1/(delta delta^2 P) (2), 1/delta and 1/(delta^2 P) (2), "
                                    "<v> (1), <v> a (3), q_m (1), q_A (4), largest wave speed (5)"),
    "upwind_fluxes, Eq. 25 in the same loop": (1, 1, 0, "C/delta or C/delta_m, as the cell needs"),
    "upwind_update, explicit part": (26, 0, 0, "delta (8), q (6), C with the deposit (12)"),
    "upwind_update, positivity test": (0, 0, 0, "compares only; the clip itself runs only "
                                                "in steps that need it"),
    "upwind_update, implicit friction": (15, 1, 1, "B (1), delta^2 P (6), the root (8)"),
}

# The same for one Runge-Kutta stage of the MUSCL schemes (drumsweep/kernels/muscl.py; every
# stage is muscl_fluxes + upwind_update, species on), per cell.
MUSCL_FLOPS = {
    "muscl_fluxes, cell loop": (3, 2, 0, "v = q/delta, B = delta - C, Eq. 25 (one division)"),
    "muscl_fluxes, faces": (46, 2, 0, ("three limited reconstructions (5 each), f = C/delta "
                                       "at the face, P (7), M (12), 1/P, the three fluxes (9)")),
    "upwind_update, explicit part": FLOPS["upwind_update, explicit part"],
    "upwind_update, implicit friction": FLOPS["upwind_update, implicit friction"],
}

# Zen (family 17h) cores have four 128-bit floating-point pipes, two for
# multiply/FMA and two for add (AMD, Software Optimization Guide for AMD Family 17h
# Processors, pub. 55723): scalar, at most 4 double operations per cycle (2 mul + 2 add);
# SIMD, 8 (two doubles per pipe; a 256-bit AVX2 operation takes two pipe slots).
PIPES = {"scalar": 4, "simd": 8}

# A published DEM run of a rotating drum (quoted from the source, nothing run here).
DEM = {
    "source": ("Lethe-DEM documentation, example 'Rotating Drum' (chaos-polymtl/lethe, "
               "doc/source/examples/dem/rotating-drum/rotating-drum.rst); solver described in "
               "Golshan et al., Lethe-DEM: an open-source parallel discrete element solver with "
               "load balancing, Comput. Part. Mech. (2022)"),
    "particles": 226080,
    "omega_rad_s": 11.6,
    "simulated_s": 10.0,  # the rotation after 2 s of loading (end time 12 s)
    "hours": 8.0,  # "Simulating the motion of the particles requires an addition 8 hours"
    "cores": 8,
    "quote": ("226080 particles, monodispersed, diameter 0.003 m; drum 0.24 m across and "
              "0.36 m long; rotational speed 11.6 rad/s; loading 'approximatively 50 minutes "
              "on 8 cores', then 'Simulating the motion of the particles requires an addition "
              "8 hours'"),
}


def cpu_info() -> tuple[str, float]:
    model, mhz = platform.processor() or platform.machine(), math.nan
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name") and model in ("", platform.machine()):
                    model = line.split(":", 1)[1].strip()
                if line.startswith("cpu MHz") and math.isnan(mhz):
                    mhz = float(line.split(":", 1)[1])
    except OSError:
        pass
    return model, mhz


@njit(cache=True)
def _horner(x, y, reps):
    # 8 independent polynomials of degree 8 per element (64 multiply-adds, 128 flops): enough
    # independent work to hide the latencies, vectorised across elements
    for _ in range(reps):
        for i in range(x.shape[0]):
            t = x[i]
            p0 = p1 = p2 = p3 = p4 = p5 = p6 = p7 = 0.5
            for _k in range(8):
                p0 = p0 * t + 0.25
                p1 = p1 * t + 0.125
                p2 = p2 * t + 0.0625
                p3 = p3 * t + 0.03125
                p4 = p4 * t + 0.375
                p5 = p5 * t + 0.1875
                p6 = p6 * t + 0.09375
                p7 = p7 * t + 0.046875
            y[i] = ((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7))
    return y[0]


@njit(cache=True, error_model="numpy")
def _divide(a, b, y, reps):
    for _ in range(reps):
        for i in range(a.shape[0]):
            y[i] = a[i] / b[i]
    return y[0]


@njit(cache=True, error_model="numpy")
def _sqrt(a, y, reps):
    for _ in range(reps):
        for i in range(a.shape[0]):
            y[i] = math.sqrt(a[i])
    return y[0]


@njit(cache=True)
def _layer_steps(k, U0, U, W, coef, dt, diag, muscl_stage):
    """``k`` upwind layer steps, or ``k`` MUSCL stages (their forward-Euler step), from U0."""
    delta, q, C = U[U_DELTA], U[U_Q], U[U_C]
    for _ in range(k):
        delta[:] = U0[U_DELTA]
        q[:] = U0[U_Q]
        C[:] = U0[U_C]
        if muscl_stage:
            muscl.muscl_fluxes(U, W, coef)
        else:
            layer.upwind_fluxes(U, W, coef)
        layer.upwind_update(U, W, coef, dt, True, W[W_DEP_SMALL], diag)


@njit(cache=True)
def _copies(k, d0, q0, C0, delta, q, C):
    for _ in range(k):
        delta[:] = d0
        q[:] = q0
        C[:] = C0


def micro(repeats: int) -> dict[str, float]:
    """Measured ns per element of the three micro-loops (1000 doubles, in L1)."""
    rng = np.random.default_rng(1)
    x = rng.uniform(0.5, 1.0, 1000)
    b = rng.uniform(0.5, 1.0, 1000)
    y = np.zeros(1000)
    reps = 2000
    n = reps * x.size
    t_h = median_time(lambda: _horner(x, y, reps), repeats, warm=True)
    t_d = median_time(lambda: _divide(x, b, y, reps), repeats, warm=True)
    t_s = median_time(lambda: _sqrt(x, y, reps), repeats, warm=True)
    return {"gflops_simd": 135 * n / t_h / 1e9, "ns_div": t_d / n * 1e9, "ns_sqrt": t_s / n * 1e9}


def layer_step(repeats: int) -> dict[str, float]:
    """ns per cell of one layer step (species, upwind) on the relaxed default core state."""
    p = Params()
    st, _ = initial_state(p, make_scene("core"))
    st.integrate(p.n_theta)  # a developed state, streak fronts in the layer
    g = st.geom
    U0 = st.U.copy()
    d0, q0, C0 = U0[U_DELTA], U0[U_Q], U0[U_C]
    lam = layer.upwind_fluxes(st.U, st.W, st.coef)
    dt = 0.9 * g.dx / lam
    k = 20000
    args = (U0, st.U, st.W, st.coef, dt, st.diag.copy())
    t_step = median_time(lambda: _layer_steps(k, *args, False), repeats, warm=True)
    t_copy = median_time(lambda: _copies(k, d0, q0, C0, st.delta, st.q, st.C), repeats, warm=True)
    ns = (t_step - t_copy) / (k * p.n_x) * 1e9
    # one MUSCL stage (the forward-Euler step of every MUSCL scheme) on the same state
    t_stage = median_time(lambda: _layer_steps(k, *args, True), repeats, warm=True)
    ns_stage = (t_stage - t_copy) / (k * p.n_x) * 1e9
    # the whole time loop of a 5-rev core run
    times, steps = [], 0
    for _ in range(max(3, repeats // 2)):
        s2, _ = initial_state(p, make_scene("core"))
        s0 = s2.diag[DIAG_STEPS]
        t = time.perf_counter()
        s2.integrate(5 * p.n_theta)
        times.append(time.perf_counter() - t)
        steps = int(s2.diag[DIAG_STEPS] - s0)
    t_loop = statistics.median(times)
    return {"ns_step": ns, "ns_stage": ns_stage, "ns_loop": t_loop / (steps * p.n_x) * 1e9,
            "t_loop": t_loop, "steps": steps, "n_x": p.n_x}


def totals(table: dict) -> tuple[int, int, int]:
    """Flops, divisions and square roots of an operation table (FLOPS, MUSCL_FLOPS)."""
    return tuple(sum(v[k] for v in table.values()) for k in range(3))


def flop_table(table: dict) -> list[str]:
    """An operation table as markdown rows, with its totals."""
    total = totals(table)
    return (["| part | flops | divisions | square roots | what |", "|---|---|---|---|---|"]
            + [f"| {k} | {a} | {b} | {c} | {d} |" for k, (a, b, c, d) in table.items()]
            + ["| **total** | " + " | ".join(f"**{t}**" for t in total) + " | |"])


def dem_rows(t_run: float) -> list[str]:
    rev = DEM["omega_rad_s"] * DEM["simulated_s"] / (2 * math.pi)
    core_h = DEM["hours"] * DEM["cores"]
    per5 = core_h / rev * 5.0  # core-hours for 5 revolutions, scaled linearly
    return [
        f"Source: {DEM['source']}. Stated there: {DEM['quote']}.",
        "",
        "| | particles / cells | revolutions | wall time | cores | core-hours per revolution |",
        "|---|---|---|---|---|---|",
        f"| DEM (Lethe, 3D drum, one bead size) | {DEM['particles']:,} particles | "
        f"{rev:.1f} ({DEM['omega_rad_s']} rad/s x {DEM['simulated_s']:g} s) | "
        f"{DEM['hours']:g} h (+ 50 min loading) | {DEM['cores']} | {core_h / rev:.2f} |",
        f"| drumsweep (continuum, 2 bead sizes, default `core` run) | 200 layer cells, "
        f"100 x 800 bed cells | 5 | {t_run:.3f} s | 1 | {t_run / 3600 / 5:.1e} |",
        "",
        f"Scaled linearly to 5 revolutions the DEM run costs {per5:.1f} core-hours, "
        f"{per5 * 3600 / t_run:.1e} times the drumsweep run. The comparison is of cost only: "
        "the DEM drum is three-dimensional, of one bead size and turns at 111 rpm "
        "(Froude number omega^2 R / g = 1.6), far from the slow rolling flow near 1 rpm that "
        "drumsweep's model describes, and it resolves what the continuum model closes with "
        "Eqs. 9-25 (the velocity profile, the segregation, the friction). At its fixed time "
        "step (1e-5 s) one revolution at the paper's 0.75 rpm is 80 s of simulated time, 148 "
        "times the 0.54 s of a revolution at 11.6 rad/s.",
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    model, mhz = cpu_info()
    m = micro(args.repeats)
    s = layer_step(args.repeats)
    flops, n_div, n_sqrt = totals(FLOPS)
    ghz = mhz / 1000.0
    peak = {k: v * ghz for k, v in PIPES.items()}
    rate_step = flops / s["ns_step"]  # GFLOP/s
    rate_loop = flops / s["ns_loop"]
    bound = n_div * m["ns_div"] + n_sqrt * m["ns_sqrt"]
    mflops, m_div, m_sqrt = totals(MUSCL_FLOPS)
    m_bound = m_div * m["ns_div"] + m_sqrt * m["ns_sqrt"]
    addmul = (flops - n_div - n_sqrt) / m["gflops_simd"]  # ns at the measured SIMD rate

    lines = [
        f"Machine: {model}, {mhz:.0f} MHz in /proc/cpuinfo (a virtual machine: the real clock "
        f"may differ), Python {platform.python_version()}, one core. Medians of "
        f"{args.repeats} repeats in one run of `python -m benchmarks.limits`. Default setting "
        "(upwind, static interface, n_x = 200, species on).",
        "",
        "**Operations per cell and layer step** (counted from the source; +, -, *, /, sqrt "
        "one each):",
        "",
        *flop_table(FLOPS),
        "",
        "**Achieved against peak, one core:**",
        "",
        "| quantity | value | note |",
        "|---|---|---|",
        f"| layer step alone | {s['ns_step']:.2f} ns per cell | {rate_step:.2f} GFLOP/s |",
        f"| whole time loop, 5-rev `core` | {s['ns_loop']:.2f} ns per cell-step | "
        f"{rate_loop:.2f} GFLOP/s counting layer flops only ({s['steps']} steps, "
        f"{s['t_loop']:.3f} s; the rest is the bed exchange, recording, step control) |",
        f"| peak, scalar (estimate) | {peak['scalar']:.1f} GFLOP/s | {PIPES['scalar']} "
        f"double operations per cycle x {ghz:.2f} GHz; achieved {100 * rate_step / peak['scalar']:.0f} % |",
        f"| peak, SIMD (estimate) | {peak['simd']:.1f} GFLOP/s | {PIPES['simd']} per cycle "
        f"(128-bit pipes, AVX2) x {ghz:.2f} GHz; achieved {100 * rate_step / peak['simd']:.0f} % |",
        f"| peak, SIMD (measured) | {m['gflops_simd']:.1f} GFLOP/s | vectorised Horner "
        f"polynomials, 8 independent chains of 8 multiply-adds per element (no FMA: fastmath is off); achieved "
        f"{100 * rate_step / m['gflops_simd']:.0f} % |",
        f"| division, vectorised (measured) | {m['ns_div']:.2f} ns per element | |",
        f"| square root, vectorised (measured) | {m['ns_sqrt']:.2f} ns per element | |",
        f"| divider + square-root bound of the step | {bound:.2f} ns per cell | {n_div} divisions "
        f"+ {n_sqrt} square roots at the measured cost: {100 * bound / s['ns_step']:.0f} % of "
        "the measured step |",
        "",
        (f"Where the step's time goes: its {n_div} divisions and {n_sqrt} square roots take "
         f"{bound:.1f} ns at the measured per-element cost, its other "
         f"{flops - n_div - n_sqrt} operations {addmul:.1f} ns at the measured SIMD rate; "
         f"together {bound + addmul:.1f} ns of the measured {s['ns_step']:.1f} ns (a plain "
         "sum: loads, stores, selects and any overlap of the units are not modelled). The "
         "closure needs 1/delta and 1/(delta^2 P) (one division gives both), Eq. 25 one "
         "quotient (by delta or by delta_m, whichever the cell needs), the wave speed and the "
         "implicit friction a square root each: delta^2 P and delta^3 M are polynomials in "
         "delta and C, the friction root takes one division, the rare positivity clip waits "
         "behind a vectorised test, the thirds are constants."),
        "",
        ("**One stage of the MUSCL schemes** (per cell; a step of `muscl`, `muscl3`, `muscl4` "
         "is 2, 3, 4 stages plus the wave speed of the state, as `upwind_fluxes` above, and "
         "the combination):"),
        "",
        *flop_table(MUSCL_FLOPS),
        "",
        (f"Measured: {s['ns_stage']:.2f} ns per cell and stage, {mflops / s['ns_stage']:.2f} "
         f"GFLOP/s; its {m_div} divisions and {m_sqrt} square root take {m_bound:.1f} ns at the "
         f"measured cost, its other {mflops - m_div - m_sqrt} operations "
         f"{(mflops - m_div - m_sqrt) / m['gflops_simd']:.1f} ns at the measured SIMD rate. "
         "The face loop divides twice (f = C/delta at the face, then 1/P): written with "
         "delta^2 P as for the cells it would divide once, but the MUSCL results would then "
         "change in the last bits, and the MUSCL reference runs of docs/benchmarks.md are "
         "kept bit for bit."),
        "",
        "**Against a DEM simulation** (published figures; no DEM run here):",
        "",
    ]
    lines += dem_rows(s["t_loop"])
    lines += ["", f"_Generated in {time.perf_counter() - t0:.0f} s._"]
    text = "\n".join(lines)
    publish("limits", text, write=not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
