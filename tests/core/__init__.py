"""Tests of pipeline.core: the numerical kernels (eigenvalues, transition matrices, quadrature)."""
