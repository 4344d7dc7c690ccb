"""Experiments: the runners behind every command, as functions a notebook can call.

- ``crossval`` (cross-validation runs on disk, ablations), ``crossval_runs`` (``factorasm
  crossval``: a dataset or twins over seeds, default folders), ``calibration`` (the twin's knobs
  fitted to the paper on calibration seeds);
- ``fit`` (``factorasm fit`` and ``decode``), ``apply`` (``factorasm apply``), ``predictions``
  (the decoded-states layout they write), ``outputs`` (a crossval run's tables);
- ``segmentation`` and ``segment_runs`` (``factorasm segment``);
- ``simulate`` (``factorasm simulate``), ``dataset_reports`` (``check``, ``audit``, ``plot``,
  ``labels``), ``tour`` (``demo``), ``plots`` and ``blocks_plots`` (figures);
- ``run_folders`` (the one rule for output folders: fresh, overwrite or resume; counts with
  their nouns are :mod:`factorasm.text`).

Benchmarks live beside the package, in ``benchmarks/``.
"""
