"""Analysis of servo runs: the paper's metrics, per-trial metrics, tables, reports and plots."""
