"""Observers: what leaves the time loop (stress log, trajectory, progress, run metadata)."""
