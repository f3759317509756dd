"""Core: the energy primitives and the numerical kernels every layer above uses.

Matrix exponentials (``expm``), quadratic forms, quadrature and the Lyapunov solvers; no
model, loop or store here. Imports nothing from the layers above."""
