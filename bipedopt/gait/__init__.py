"""Gaits: catalog of phase sequences, splines and the closed-chain parametrization."""
