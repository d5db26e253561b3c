"""Torch-free visual servoing: controller, Jacobian, rigs (simulated and real), experiments."""
