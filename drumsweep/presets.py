"""Named accuracy presets: Params fields chosen from the work-precision study.

Measured by ``python -m benchmarks.work_precision --quick`` (fine reference:
MUSCL, n_x = 400, cfl 0.25; see docs/benchmarks.md, section work_precision,
for the table; the full study with an n_x = 1600 reference has not been run
yet). Errors: steady = relative L2 of delta over |x| <= 0.9 L against the
scipy ODE; transient = relative L2 of the q_mid series (core_streak, 3 rev)
against the fine run; times are the compiled 3-rev time loop on one shared core.

- ``fast``: upwind, n_x = 100, cfl 0.9: steady 0.80 %, bed L1 0.0066, 0.032 s.
- ``default``: MUSCL, n_x = 100, cfl 0.5: steady 0.073 %, bed L1 0.0014, 0.145 s.
- ``reference``: MUSCL, n_x = 400, cfl 0.5: steady 0.005 % (from tests/test_muscl's
  convergence run; not timed in the quick study).
- ``paper``: the paper's first-order upwind with its fixed dt = 1e-4/omega, n_x = 200:
  steady 0.40 %, 0.75 s.

The transient error (q_mid) is 4.1-4.5 % for every setting, both schemes: it does
not converge with n_x, so it measures a difference of the reference set-up
(probably n_r = n_x / 2, i.e. a different bed grid), not the layer scheme;
the presets are not chosen on it. The pattern measure finds no streaks after
5 rev in any run, the fine one included.

Use as ``Params(**PRESETS["default"])`` or ``params.replace(**PRESETS["fast"])``.
"""

PRESETS = {
    "fast": dict(scheme="upwind", n_x=100, dt_policy="cfl", cfl=0.9),
    "default": dict(scheme="muscl", n_x=100, dt_policy="cfl", cfl=0.5),
    "reference": dict(scheme="muscl", n_x=400, dt_policy="cfl", cfl=0.5),
    "paper": dict(scheme="upwind", n_x=200, dt_policy="fixed", dt_fixed=1e-4),
}
