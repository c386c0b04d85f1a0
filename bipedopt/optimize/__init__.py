"""Optimization: problem building, solving, speed sweeps."""
