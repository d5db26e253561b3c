"""The paper's experiments on the simulated bench and on the rig: registration, operator, view, workers."""
