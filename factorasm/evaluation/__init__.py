"""Evaluation: segmentation metrics (:mod:`~factorasm.evaluation.metrics`), action sequences
derived from state sequences (:mod:`~factorasm.evaluation.actions`), run reports and seeds.

Every public name of :mod:`factorasm.evaluation.metrics` (its ``__all__``: ``accuracy``,
``edit_score``, ``overlap_score``, ``f1_at_k``, ``pooled_f1_at_k``, ``video_report``,
``format_mean_std``, ...) is importable from here too.
"""

from factorasm.evaluation import metrics
from factorasm.evaluation.metrics import *  # noqa: F403 - the public metrics, listed once in metrics.__all__

__all__ = list(metrics.__all__)
