"""Benchmarks of factorasm, kept beside the library as networkx, scikit-learn and GTSAM keep theirs.

Nothing in ``factorasm/`` imports this package; ``factorasm bench NAME --json`` loads it from
the source checkout (an installed wheel does not ship it) and prints one JSON object:

- :mod:`benchmarks.symmetry`: canonical keys and look-ups up to symmetry (``bench symmetry``);
- :mod:`benchmarks.score`: (frame x hypothesis) scores/s of the pose-graph factor's fast path
  against the strongest GTSAM formulation (:mod:`benchmarks.component_graphs`) and the
  library's per-part GTSAM graphs, on the chair twin (``bench score``);
- :mod:`benchmarks.decode`: semi-Markov inference against the plain O(T D S^2) dynamic program
  (:mod:`benchmarks.reference_dp`) and torch-struct (:mod:`benchmarks.peer`) (``bench decode``);
- :mod:`benchmarks.identify`: how often each factor ranks a twin frame's true state first
  (``bench identify``);
- :mod:`benchmarks.crossval`: the full cross-validation per executor (``bench crossval``).

:mod:`benchmarks.twin` gives the benchmarks the twin's frames as the recogniser sees them, and
:mod:`benchmarks.timing` the warm, interleaved timing protocol. Tests: ``tests/test_benchmarks.py``
and ``tests/test_peer_torch_struct.py``.

Timings are wall-clock on whatever machine runs them: compare figures measured side by side in
one run (ratios), not absolute times across machines. Every timed figure is the best and the
median of interleaved repeats after a warm-up (:mod:`benchmarks.timing`).
"""
