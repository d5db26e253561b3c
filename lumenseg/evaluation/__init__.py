"""Cross-validation, test-set evaluation, statistics and the report (the paper's ablation)."""
