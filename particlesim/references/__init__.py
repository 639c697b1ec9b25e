"""Analytic reference solutions against which runs are judged."""
