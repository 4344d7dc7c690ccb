"""The fitted-pipeline folder format shared by every fitted thing factorasm saves.

A fitted pipeline is a folder (no pickle; arrays are read with ``allow_pickle=False``):

- ``pipeline.json``: ``format`` (:data:`FORMAT`), ``format_version`` (:data:`FORMAT_VERSION`),
  ``kind`` (:data:`KINDS`: an ``assembly`` pipeline of ``factorasm fit``, a ``segmenter`` of
  ``factorasm segment --save``; a file without ``kind`` is an assembly pipeline), the library
  versions that wrote it, and what the kind stores;
- ``arrays.npz``: its arrays, among them the segmental model's (:func:`crf_arrays`):
  transition edges ``transition_src``, ``transition_dst``, ``transition_weight``, ``start``,
  ``end``, ``max_duration`` and, for a fitted duration table, ``duration_log_prob``.

:func:`write_folder` writes one atomically; :func:`read_document` reads ``pipeline.json`` and
refuses another format, a newer version or another kind with a :class:`PipelineError` naming
the file; :func:`read_arrays` and :func:`crf_from_arrays` read the arrays back.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from factorasm.errors import FactorasmError
from factorasm.segmental import SemiMarkovCRF, Transitions

FORMAT = "factorasm-pipeline"
FORMAT_VERSION = 2
"""1: assembly pipelines only; 2: adds ``kind`` (segmenters). Version 1 files read as assembly pipelines."""
KINDS = {"assembly": "factorasm fit / factorasm apply", "segmenter": "factorasm segment --save / --pipeline"}
CRF_ARRAYS = ("transition_src", "transition_dst", "transition_weight", "start", "end", "max_duration")


class PipelineError(FactorasmError):
    """A pipeline that cannot be fitted, written, read or applied; the message says why."""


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


def read_document(path: str | Path, kind: str) -> dict[str, object]:
    """``pipeline.json`` of the folder ``path``, checked to be a pipeline of ``kind``."""
    document_path = Path(path) / "pipeline.json"
    try:
        document = json.loads(document_path.read_text())
    except FileNotFoundError:
        raise PipelineError(f"{document_path}: no such file (is {path} a folder written by "
                            f"{KINDS[kind].split(' / ')[0]}?)") from None
    except json.JSONDecodeError as error:
        raise PipelineError(f"{document_path}, line {error.lineno}: not JSON ({error.msg})") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise PipelineError(f"{document_path}: not a factorasm pipeline (format {document.get('format')!r}, "
                            f"expected {FORMAT!r})" if isinstance(document, dict) else f"{document_path}: not a pipeline")
    version = document.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise PipelineError(f"{document_path}: format version {version!r}; this factorasm reads versions up to "
                            f"{FORMAT_VERSION} (upgrade factorasm)")
    found = document.get("kind", "assembly")
    if found != kind:
        use = KINDS.get(str(found), "an unknown tool")
        raise PipelineError(f"{document_path}: a {found!r} pipeline (use {use}), not a {kind!r} one")
    return document


def read_arrays(path: str | Path) -> tuple[dict[str, np.ndarray], Path]:
    """The arrays of the folder ``path`` and the file they came from."""
    arrays_path = Path(path) / "arrays.npz"
    try:
        with np.load(arrays_path, allow_pickle=False) as arrays:
            return {name: arrays[name] for name in arrays.files}, arrays_path
    except FileNotFoundError:
        raise PipelineError(f"{arrays_path}: no such file") from None
