"""Experiments: benchmarks now; metrics, cross-validation, reports and plots as they land."""
