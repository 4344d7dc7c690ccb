"""One loader for every kind of fitted pipeline: :func:`load` reads ``pipeline.json``'s ``kind``
(:data:`~factorasm.pipelines.files.KINDS`) and returns the object that kind's ``fit`` returned."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from factorasm.pipelines.files import read_header
from factorasm.pipelines.pipeline import KIND as ASSEMBLY
from factorasm.pipelines.pipeline import Pipeline
from factorasm.pipelines.pipeline import load as load_pipeline
from factorasm.pipelines.segmenter import KIND as SEGMENTER
from factorasm.pipelines.segmenter import Segmenter, load_segmenter

LOADERS: dict[str, Callable[[str | Path], Pipeline | Segmenter]] = {ASSEMBLY: load_pipeline, SEGMENTER: load_segmenter}
"""The loader of each kind (the keys are :data:`~factorasm.pipelines.files.KINDS`'; tested)."""


def load(path: str | Path) -> Pipeline | Segmenter:
    """The fitted pipeline saved in the folder ``path``: a :class:`~factorasm.pipelines.pipeline.Pipeline`
    (kind ``assembly``, or a file without ``kind``) or a :class:`~factorasm.pipelines.segmenter.Segmenter`
    (kind ``segmenter``). Another kind raises :class:`~factorasm.pipelines.files.UnknownKindError`
    naming the file and the kinds this version reads; any other problem a
    :class:`~factorasm.pipelines.files.PipelineError` naming the file."""
    _, kind = read_header(path)
    return LOADERS[kind](path)
