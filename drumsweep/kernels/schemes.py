"""What each numerical scheme (``layout.SCHEMES``, by its id) does per layer step, as plain
numbers that ``Params`` and the run plan read without loading the compiled kernels; why
they are these: ``drumsweep.kernels.muscl``."""

#: Runge-Kutta stages of each scheme (upwind: one Euler step)
STAGES = (1, 2, 3, 4)
#: largest Courant number (lam dt / dx) each scheme allows
CFL_MAX = (1.0, 0.5, 0.95, 1.35)
