"""The fitted-pipeline folder format shared by every fitted thing factorasm saves.

A fitted pipeline is a folder (no pickle; arrays are read with ``allow_pickle=False``):

- ``pipeline.json``: ``format`` (:data:`FORMAT`), ``format_version`` (:data:`FORMAT_VERSION`),
  ``kind`` (:data:`KINDS`: an ``assembly`` pipeline of ``factorasm fit``, a ``segmenter`` of
  ``factorasm segment --save``; a file without ``kind`` is an assembly pipeline), ``versions``
  (the library versions that wrote it, with ``format_version``), ``segmental`` (the segmental
  model's weights and transition layout, :func:`crf_arrays`; ``null`` for none), and what the
  kind stores;
- ``arrays.npz``: its arrays, among them the segmental model's (:func:`crf_arrays`):
  transition edges ``transition_src``, ``transition_dst``, ``transition_weight``, ``start``,
  ``end``, ``max_duration`` and, for a fitted duration table, ``duration_log_prob``.

:func:`write_fitted` writes one atomically; :func:`read_header` reads ``pipeline.json`` and
refuses another format, a newer version or a kind this version does not know, with a
:class:`PipelineError` naming the file; :func:`read_fitted` also checks the kind and turns a
missing or mistyped field into a :class:`PipelineError` naming the file; :func:`read_segmental`
reads the arrays and the segmental model back.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from factorasm.errors import FactorasmError
from factorasm.segmental import SemiMarkovCRF, Transitions

FORMAT = "factorasm-pipeline"
FORMAT_VERSION = 2
"""1: assembly pipelines only; 2: adds ``kind`` (segmenters). Version 1 files read as assembly pipelines."""
KINDS = {"assembly": "factorasm fit / factorasm apply", "segmenter": "factorasm segment --save / --pipeline"}
"""Each kind of fitted pipeline and the commands that write / read it."""
CRF_ARRAYS = ("transition_src", "transition_dst", "transition_weight", "start", "end", "max_duration")
Fitted = TypeVar("Fitted")


class PipelineError(FactorasmError):
    """A pipeline that cannot be fitted, written, read or applied; the message says why."""


class UnknownKindError(PipelineError):
    """A ``pipeline.json`` whose ``kind`` this version of factorasm does not know; names the
    file, the kind and the kinds it knows (:data:`KINDS`)."""

    def __init__(self, path: Path, kind: object) -> None:
        self.path, self.kind, self._arguments = path, kind, (path, kind)
        super().__init__(f"{path}: kind {kind!r} is not one this factorasm reads; it reads: "
                         + ", ".join(f"{name} ({tools})" for name, tools in KINDS.items()))


def crf_arrays(crf: SemiMarkovCRF) -> tuple[dict[str, object], dict[str, np.ndarray]]:
    """The JSON fields (weights, transition layout) and the arrays that store ``crf``."""
    fields = {"w_obs": crf.w_obs, "w_seq": crf.w_seq, "w_dur": crf.w_dur, "dense_transitions": not crf.transitions.is_sparse}
    arrays = {"transition_src": crf.transitions.src, "transition_dst": crf.transitions.dst,
              "transition_weight": crf.transitions.weight, "start": crf.start, "end": crf.end,
              "max_duration": crf.max_duration}
    if crf.duration_log_prob is not None:
        arrays["duration_log_prob"] = crf.duration_log_prob
    return fields, arrays


def crf_from_arrays(arrays: dict[str, np.ndarray], fields: dict[str, object], num_states: int,
                    where: Path) -> SemiMarkovCRF:
    """The model :func:`crf_arrays` stored (``where``: the arrays file, for messages)."""
    missing = [n for n in CRF_ARRAYS if n not in arrays]
    if missing:
        raise PipelineError(f"{where}: missing arrays {', '.join(missing)}")
    sparse = Transitions.sparse(num_states, arrays["transition_src"], arrays["transition_dst"],
                                arrays["transition_weight"])
    transitions = Transitions.dense(sparse.to_dense()) if fields["dense_transitions"] else sparse
    return SemiMarkovCRF(transitions, arrays["start"], arrays["end"], arrays["max_duration"],
                         arrays.get("duration_log_prob"), w_obs=float(fields["w_obs"]),
                         w_seq=float(fields["w_seq"]), w_dur=float(fields["w_dur"]))


def write_fitted(path: str | Path, kind: str, document: dict[str, object], crf: SemiMarkovCRF | None,
                 arrays: dict[str, np.ndarray], versions: dict[str, str], overwrite: bool) -> Path:
    """Write a fitted pipeline of ``kind`` to the folder ``path`` (module docstring): ``document``
    with the header, ``versions`` (plus this ``format_version``) and the segmental model
    ``crf``'s fields; ``arrays`` beside the model's arrays."""
    fields, model_arrays = crf_arrays(crf) if crf is not None else (None, {})
    document = {**document, "versions": {**versions, "format_version": str(FORMAT_VERSION)}, "segmental": fields}
    return write_folder(path, kind, document, {**model_arrays, **arrays}, overwrite)


def write_folder(path: str | Path, kind: str, document: dict[str, object], arrays: dict[str, np.ndarray],
                 overwrite: bool) -> Path:
    """Write ``document`` (with the format header added) and ``arrays`` to the folder ``path``,
    atomically: written beside it and renamed into place. An existing folder is refused unless
    ``overwrite``, and never replaced when it is not a pipeline folder."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise PipelineError(f"{path} already exists; pass overwrite=True (--overwrite) or choose another path")
    if path.exists() and not (path / "pipeline.json").is_file():
        raise PipelineError(f"{path} exists and is not a pipeline folder (no pipeline.json); it is not replaced")
    header = {"format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind}
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}-"))
    try:
        staging.chmod(0o755)
        (staging / "pipeline.json").write_text(json.dumps({**header, **document}, indent=1, allow_nan=False))
        np.savez(staging / "arrays.npz", **arrays)
    except ValueError as error:  # a value JSON cannot hold (NaN, infinity)
        shutil.rmtree(staging, ignore_errors=True)
        raise PipelineError(f"{path}: cannot be written ({error})") from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if path.exists():
        shutil.rmtree(path)
    os.replace(staging, path)
    return path


def read_header(path: str | Path, expected: str | None = None) -> tuple[dict[str, object], str]:
    """``pipeline.json`` of the folder ``path`` and its kind, checked to be a factorasm pipeline
    of a version and a kind this factorasm reads (:class:`UnknownKindError` otherwise).
    ``expected``: the kind the caller wants, for the message when the file is missing."""
    document_path = Path(path) / "pipeline.json"
    try:
        document = json.loads(document_path.read_text())
    except FileNotFoundError:
        writers = [KINDS[expected]] if expected in KINDS else KINDS.values()
        raise PipelineError(f"{document_path}: no such file (is {path} a folder written by "
                            f"{' or '.join(w.split(' / ')[0] for w in writers)}?)") from None
    except json.JSONDecodeError as error:
        raise PipelineError(f"{document_path}, line {error.lineno}: not JSON ({error.msg})") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise PipelineError(f"{document_path}: not a factorasm pipeline (format {document.get('format')!r}, "
                            f"expected {FORMAT!r})" if isinstance(document, dict) else f"{document_path}: not a pipeline")
    version = document.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise PipelineError(f"{document_path}: format version {version!r}; this factorasm reads versions up to "
                            f"{FORMAT_VERSION} (upgrade factorasm)")
    kind = document.get("kind", "assembly")
    if not isinstance(kind, str) or kind not in KINDS:
        raise UnknownKindError(document_path, kind)
    return document, kind


def read_document(path: str | Path, kind: str) -> dict[str, object]:
    """``pipeline.json`` of the folder ``path``, checked (:func:`read_header`) to be a pipeline of ``kind``."""
    document, found = read_header(path, kind)
    if found != kind:
        raise PipelineError(f"{Path(path) / 'pipeline.json'}: a {found!r} pipeline (use {KINDS[found]}), "
                            f"not a {kind!r} one")
    return document


def read_fitted(path: str | Path, kind: str, parse: Callable[[Path, dict[str, object]], Fitted]) -> Fitted:
    """``parse(folder, document)`` of the folder ``path``'s checked ``pipeline.json``
    (:func:`read_document`); a field that ``parse`` finds missing (``KeyError``) or of the
    wrong type or shape (``TypeError``, ``ValueError``, ``AttributeError``) becomes a
    :class:`PipelineError` naming the file."""
    folder = Path(path)
    document = read_document(folder, kind)
    try:
        return parse(folder, document)
    except KeyError as error:
        raise PipelineError(f"{folder / 'pipeline.json'}: missing field {error.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as error:
        raise PipelineError(f"{folder / 'pipeline.json'}: unreadable {kind} pipeline "
                            f"({type(error).__name__}: {error})") from None


def read_segmental(path: Path, document: dict[str, object],
                   num_states: int) -> tuple[SemiMarkovCRF | None, dict[str, np.ndarray]]:
    """The segmental model of the folder ``path`` over ``num_states`` states (``None`` where
    ``document["segmental"]`` is ``null``: no arrays are read) and the folder's arrays."""
    if document["segmental"] is None:
        return None, {}
    arrays, arrays_path = read_arrays(path)
    return crf_from_arrays(arrays, document["segmental"], num_states, arrays_path), arrays


def read_arrays(path: str | Path) -> tuple[dict[str, np.ndarray], Path]:
    """The arrays of the folder ``path`` and the file they came from."""
    arrays_path = Path(path) / "arrays.npz"
    try:
        with np.load(arrays_path, allow_pickle=False) as arrays:
            return {name: arrays[name] for name in arrays.files}, arrays_path
    except FileNotFoundError:
        raise PipelineError(f"{arrays_path}: no such file") from None
