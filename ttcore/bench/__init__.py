"""Measurement harnesses: stability matrix (and, later, Table-1 runs and sweeps)."""
