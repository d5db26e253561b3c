"""The simulated world: phantoms, the tendon-driven robot and the endoscopic renderer."""
