"""Measuring solvers: convergence sweeps, observed orders, local errors and their cost."""
