"""Named accuracy presets: Params fields chosen from the work-precision study.

Measured by ``python -m benchmarks.work_precision`` (full study; table in
docs/benchmarks.md, section work_precision). Fine reference: MUSCL at
n_x = 1600, n_r = 800, n_theta = 6400, cfl 0.5, i.e. 8x the default
resolution, 8x the bed resolution and an eighth of the time step. Every run
of the study uses n_r = n_x / 2 and n_theta = max(800, 4 n_x); for the presets
below with n_x <= 200 that is the default n_theta = 800.

Errors: steady = relative L2 of delta over |x| <= 0.9 L against the scipy ODE;
transient = larger of the relative L2 differences of the 0.02-rev running
means of q_mid and uA_mid (core_streak, 3 rev) from the fine run; streaks =
drumsweep.analysis streak count of the moving-interface ``core`` bed after
5 rev (f_c = "track"), reference 6 (regime "streaks"). Times: compiled time
loop of the 3-rev ``core_streak`` run (and the 5-rev moving ``core`` run),
median of 3, on 2 cores shared with other work (expect +-30 %).

- ``fast``: MUSCL, n_x = 50, cfl 0.3: steady 0.35 %, transient 0.44 %,
  8 streaks, 0.067 s (0.15 s). The cheapest setting meeting steady < 1 %,
  transient < 2 % and the regime / count band (6-9) of the resolved runs and
  the reference (no setting gives the reference's exact count of 6). Its bed
  has only 25 rings; cfl 0.5 at n_x = 50 has the same errors in 0.045 s but
  10 streaks (the count at n_x = 50 is 8, 10, 9 for cfl 0.3, 0.5, fixed dt).
- ``default``: the Params defaults, upwind, n_x = 200, cfl 0.9: steady 0.40 %,
  transient 0.38 %, 8 streaks, 0.081 s (0.22 s). Kept as the default: it meets
  both error targets and its streak count lies in the band of the resolved
  runs, with a 100-ring bed (the streak metrics need about 0.03 R of radial
  resolution: ``fast``'s 25 rings, 0.04 R each, miss narrow streaks), and it
  is the paper's scheme, on which docs/reproduction.md was made.
- ``accurate``: MUSCL, n_x = 100, cfl 0.5: steady 0.073 %, transient 0.36 %,
  10 streaks, 0.12 s (0.29 s): 5x smaller steady error than ``default`` for
  ~1.5x its time, but a 50-ring bed.
- ``reference``: the study's fine reference, MUSCL, n_x = 1600, n_theta = 6400,
  cfl 0.5: 6 streaks, 41 s (106 s); steady error ~3e-4 % (extrapolated, second
  order, from 0.0013 % at n_x = 800). Carries roll waves (see below).
- ``paper``: the paper's first-order upwind with its fixed dt = 1e-4/omega,
  n_x = 200: steady 0.40 %, transient 0.40 %, 10 streaks, 0.54 s (0.93 s).
  (Fixed dt breaks the CFL limit at n_x >= 800 upwind, >= 400 MUSCL.)

Caveats (details in docs/benchmarks.md):

- The transient measure does not converge and does not rank the settings:
  every setting sits at 0.36-0.65 %, a floor of ~0.35 % set by the residual
  roll waves of the fine reference. The raw (unfiltered) q_mid series differ
  from the reference by 18-19 % for every setting: at fine resolution the layer
  carries roll waves (wavelength ~0.1 R, q(0) between 0.2 and 1.3 omega R^2)
  that the coarse runs damp numerically; their phase is not reproducible.
- Streak counts after 5 rev are 6-9 over the resolved runs (n_x >= 400) and
  8-10 for MUSCL at n_x 50-200 (chaotic: they change with the time step at
  fixed n_x); the bed L1 difference (0.12-0.23) does not converge. Only coarse
  upwind (n_x <= 100: 1-2 streaks, "partial" at 50) is systematically wrong.
- MUSCL is second order in the steady measure (upwind first): at equal steady
  error it is 2x (0.35 %) to >20x (0.07 %) cheaper than upwind.

Regime labels (``python -m benchmarks.label_accuracy``; docs/benchmarks.md, section
label_accuracy): 40 random points of the regime map's box (moving interface, ``core``,
5 rev, f_c = "track"), each against MUSCL at n_x = 400 with the same layer model. That
reference agrees with MUSCL at n_x = 200 on 39 of the 40 labels and with MUSCL at
n_x = 800 on 19 of the first 20 (paper layer; 20 of 20 for the hydrostatic layer).
Share of the reference's labels, paper layer: ``fast`` 85 %, ``default`` 87.5 %,
``accurate`` 97.5 %, ``paper`` 87.5 %; the default's five misses all lie within 0.0033 of
f_c_offset = 0 (the knife-edge, docs/benchmarks.md, knife_edge). ``accurate`` is the
cheapest setting above 95 %, but at 2.2x the default's per-run cost (median of 12
points x 3, interleaved; 2.3x in the table), above the 2x that would justify making it
the sweep default, and with the hydrostatic layer it gives 87.5 % too.

- ``map``: upwind, n_x = 280 (n_r 140), n_theta = 1120, cfl 0.9: the sweep default of
  sweeps/regime_map.toml, the cheapest setting of the table with at least 95 % of the
  reference's labels (38 of 40, paper layer; 90 % with the hydrostatic layer) at no more
  than 2x the default's per-run cost: 1.90x (median over 20 points of the per-point
  ratio, interleaved with the default; 1.99x as a ratio of medians; 1.92x in cell
  updates). Both margins are thin: n_x = 260 gives 90 %, n_x = 300 95 % at 2.1x. Its
  series cadences must be multiples of 1/1120 rev (0.0125 rev, not 0.01).

Use as ``Params(**PRESETS["default"])`` or ``params.replace(**PRESETS["fast"])``.
"""

PRESETS = {
    "fast": dict(scheme="muscl", n_x=50, n_theta=800, dt_policy="cfl", cfl=0.3),
    "default": dict(scheme="upwind", n_x=200, n_theta=800, dt_policy="cfl", cfl=0.9),
    "accurate": dict(scheme="muscl", n_x=100, n_theta=800, dt_policy="cfl", cfl=0.5),
    "reference": dict(scheme="muscl", n_x=1600, n_theta=6400, dt_policy="cfl", cfl=0.5),
    "paper": dict(scheme="upwind", n_x=200, n_theta=800, dt_policy="fixed", dt_fixed=1e-4),
    "map": dict(scheme="upwind", n_x=280, n_theta=1120, dt_policy="cfl", cfl=0.9),
}
