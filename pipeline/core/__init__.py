"""Core: the energy primitives and the numerical kernels every layer above uses.

Matrix exponentials (``expm``), quadratic forms, quadrature, the Lyapunov solvers and a
bracketed root finder (``roots``); no model, loop or store here. Imports nothing from the layers above."""
