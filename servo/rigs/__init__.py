"""Rigs the loop drives: the simulated one (SimRig), a linear toy (tests), the real hardware."""
