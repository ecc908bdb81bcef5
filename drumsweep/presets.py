"""Named accuracy presets: Params fields chosen by the benchmarks of docs/benchmarks.md.

Errors of the steady pure layer (relative L2 of delta against the ODE) and times of the
compiled 5-rev moving-interface ``core`` run are in docs/benchmarks.md (work_precision,
core); regime-label shares against MUSCL at n_x = 400 in its label_accuracy section.

- ``fast``: MUSCL, n_x = 50, cfl 0.3: steady error 0.35 %, a 25-ring bed.
- ``default``: the Params defaults, the paper's upwind scheme at n_x = 200, cfl 0.9:
  steady error 0.40 %.
- ``accurate``: MUSCL, n_x = 100, cfl 0.5: steady error 0.07 %.
- ``reference``: MUSCL, n_x = 1600, n_theta = 6400, cfl 0.5, the work-precision study's
  fine reference (about a minute per run).
- ``paper``: the paper's upwind scheme with its fixed dt = 1e-4/omega, n_x = 200.
- ``map``: MUSCL with 4 Runge-Kutta stages, n_x = 140 (n_r 70), cfl 1.35: the regime
  maps' setting (sweeps/regime_map.toml). Chosen by ``benchmarks.label_accuracy`` on its
  choosing sample as the cheapest setting with at least 97 % of the reference's labels
  there for both layer models and the reference's label of the Fig. 13 point; its share
  on fresh points: docs/benchmarks.md (label_accuracy).

Use as ``Params(**PRESETS["default"])`` or ``params.replace(**PRESETS["fast"])``.
"""

PRESETS = {
    "fast": dict(scheme="muscl", n_x=50, n_theta=800, dt_policy="cfl", cfl=0.3),
    "default": dict(scheme="upwind", n_x=200, n_theta=800, dt_policy="cfl", cfl=0.9),
    "accurate": dict(scheme="muscl", n_x=100, n_theta=800, dt_policy="cfl", cfl=0.5),
    "reference": dict(scheme="muscl", n_x=1600, n_theta=6400, dt_policy="cfl", cfl=0.5),
    "paper": dict(scheme="upwind", n_x=200, n_theta=800, dt_policy="fixed", dt_fixed=1e-4),
    "map": dict(scheme="muscl4", n_x=140, n_theta=800, dt_policy="cfl", cfl=1.35),
}
