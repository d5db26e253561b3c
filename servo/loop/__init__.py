"""The servo loop: its settings, detection adapter, telemetry, signals, watchdogs, validation and one run."""
