"""The estimators, in one shape (scikit-learn's ``fit`` / ``predict``, dynamax's frozen parameters).

Two kinds, each fitted by a function that returns a frozen object with ``.predict(...)`` and
``.save(path, overwrite=False)``, and read back by one :func:`load` that dispatches on the kind
the folder's ``pipeline.json`` names (:mod:`~factorasm.pipelines.files`):

=============  =========================  ===========================================  ==============
kind           fit                        predict                                      object
=============  =========================  ===========================================  ==============
``assembly``   :func:`fit_pipeline`       ``.predict(dataset, video)``: times, states  :class:`Pipeline`
``segmenter``  :func:`fit_segmenter`      ``.predict(log_scores)``: (T,) classes       :class:`Segmenter`
=============  =========================  ===========================================  ==============

Below them: the fold protocol (:mod:`~factorasm.pipelines.protocol`), the corpus
(:mod:`~factorasm.pipelines.corpus`), the saved format (:mod:`~factorasm.pipelines.files`), the
grid-edge check (:mod:`~factorasm.pipelines.grid`) and the segmenter's baselines
(:mod:`~factorasm.pipelines.baselines`). Weights have one name each: ``w_obs`` is the assembly
pipeline's segment-level observation weight (grid :data:`W_OBS_GRID`), ``w_frame`` the
segmenter's per-frame one (grid :data:`W_FRAME_GRID`).

Modules of this package import each other by their own paths (``factorasm.pipelines.files``),
never this package, so re-exporting here makes no import circle.
"""

from factorasm.pipelines.corpus import PreparationError, prepare_videos
from factorasm.pipelines.files import FORMAT_VERSION, KINDS, PipelineError, UnknownKindError
from factorasm.pipelines.grid import GridEdgeWarning, grid_edge_warning
from factorasm.pipelines.loading import load
from factorasm.pipelines.pipeline import EmptyVideoError, Pipeline
from factorasm.pipelines.pipeline import fit as fit_pipeline
from factorasm.pipelines.protocol import W_OBS_GRID, FoldSettings
from factorasm.pipelines.segmenter import W_FRAME_GRID, Segmenter, SegmenterSettings, fit_segmenter

__all__ = [
    "FORMAT_VERSION", "KINDS", "W_FRAME_GRID", "W_OBS_GRID", "EmptyVideoError", "FoldSettings", "GridEdgeWarning",
    "Pipeline", "PipelineError", "PreparationError", "Segmenter", "SegmenterSettings", "UnknownKindError",
    "fit_pipeline", "fit_segmenter", "grid_edge_warning", "load", "prepare_videos",
]
