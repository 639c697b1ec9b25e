"""Benchmarks (scripts, not tests): ``python -m benchmarks.run_all`` runs them all."""
