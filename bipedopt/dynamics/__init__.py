"""Dynamics: symbolic model, contacts and impacts, force distribution."""
