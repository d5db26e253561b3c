"""Test helpers and test doubles (not part of any package): configs, toy models, toy data, toy rigs."""
