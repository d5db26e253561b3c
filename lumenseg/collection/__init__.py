"""Closed-loop data collection on the simulated bench: lumenseg-collect, its rounds, wall views."""
