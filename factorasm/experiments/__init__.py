"""Experiments: metrics, cross-validation (protocol, executors, outputs, reports, plots),
experiments over several twin seeds, and calibrating the twin's knobs to the paper.
Benchmarks live beside the package, in ``benchmarks/``."""
