"""Observed part poses over time: the input every geometric factor scores.

Rotations are checked: within ``1e-6`` of orthonormal they are taken as they are (float
round-off); within ``1e-2`` they are replaced by the closest rotation (SVD) with a
:class:`~factorasm.errors.RotationProjectedWarning` saying how many; beyond that, or with a
determinant below 0, they are refused with the frame and part named. Unobserved entries may
hold anything (NaN too) and are replaced by the identity.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.assembly import AssemblyModel
from factorasm.errors import PoseInputError, RotationProjectedWarning
from factorasm.geometry.lie import closest_rotation

ROUND_OFF = 1e-6
PROJECT_UP_TO = 1e-2


@dataclass(frozen=True)
class PoseObservations:
    """``poses`` (T, N, 4, 4) ``T_world_part`` of ``parts`` (N names), present where
    ``observed`` (T, N); optional ``covariance`` (T, N, 6, 6) in GTSAM's ``[omega, v]`` order
    (NaN or absent: use the factor's noise). Build with :meth:`create`, which validates."""

    parts: tuple[str, ...]
    poses: NDArray[np.float64]
    observed: NDArray[np.bool_]
    covariance: NDArray[np.float64] | None = None

    @classmethod
    def create(cls, parts: Sequence[str], poses: ArrayLike, observed: ArrayLike | None = None,
               covariance: ArrayLike | None = None) -> PoseObservations:
        """Validate and normalise (``observed`` default: every finite pose)."""
        names = tuple(parts)
        if len(set(names)) != len(names):
            raise PoseInputError(f"part names repeat: {list(names)}")
        array = np.array(poses, dtype=np.float64)
        if array.ndim != 4 or array.shape[1:] != (len(names), 4, 4):
            raise PoseInputError(f"poses must be (T, N={len(names)}, 4, 4), got shape {array.shape}")
        finite = np.isfinite(array).all(axis=(2, 3))
        present = finite if observed is None else np.asarray(observed, dtype=bool)
        if present.shape != array.shape[:2]:
            raise PoseInputError(f"observed must be {array.shape[:2]}, got shape {present.shape}")
        _refuse(present & ~finite, names, "is observed but not finite (NaN or inf)")
        array[~present] = np.eye(4)
        _refuse(present & (np.abs(array[..., 3, :] - [0, 0, 0, 1]).max(axis=-1) > ROUND_OFF), names,
                "has a last row other than [0, 0, 0, 1]")
        rotation = array[..., :3, :3]
        deviation = np.abs(np.swapaxes(rotation, -1, -2) @ rotation - np.eye(3)).max(axis=(-1, -2))
        _refuse(present & (deviation > PROJECT_UP_TO), names,
                f"has a rotation more than {PROJECT_UP_TO} from orthonormal (|R^T R - I|)")
        _refuse(present & (np.linalg.det(rotation) < 0), names, "has a reflection, not a rotation (det < 0)")
        fix = present & (deviation > ROUND_OFF)
        if fix.any():
            array[fix, :3, :3] = closest_rotation(rotation[fix])
            warnings.warn(f"{int(fix.sum())} observed rotations were up to {deviation[fix].max():.1e} from "
                          f"orthonormal and were replaced by the closest rotations", RotationProjectedWarning,
                          stacklevel=2)
        cov = None
        if covariance is not None:
            cov = np.array(covariance, dtype=np.float64)
            if cov.shape != (*array.shape[:2], 6, 6):
                raise PoseInputError(f"covariance must be {(*array.shape[:2], 6, 6)}, got shape {cov.shape}")
            given = present & np.isfinite(cov).all(axis=(2, 3))
            eigen = np.linalg.eigvalsh(np.where(given[..., None, None], (cov + np.swapaxes(cov, -1, -2)) / 2, np.eye(6)))
            _refuse(given & (eigen.min(axis=-1) <= 0), names, "has a covariance that is not positive definite")
            cov[~given] = np.nan
        return cls(names, array, present, cov)

    @property
    def num_frames(self) -> int:
        """T."""
        return self.poses.shape[0]

    def for_model(self, model: AssemblyModel) -> PoseObservations:
        """The same observations in the model's part order; parts not given are unobserved.
        A part the model lacks is an error naming the valid parts."""
        unknown = [p for p in self.parts if p not in model.part_index]
        if unknown:
            raise PoseInputError(f"observations name parts the model '{model.name}' lacks: {unknown}; "
                                 f"its parts: {', '.join(model.part_names)}")
        if self.parts == tuple(model.part_names):
            return self
        shape = (self.num_frames, len(model.part_names))
        poses = np.tile(np.eye(4), (*shape, 1, 1))
        observed = np.zeros(shape, dtype=bool)
        covariance = None if self.covariance is None else np.full((*shape, 6, 6), np.nan)
        for k, part in enumerate(self.parts):
            i = model.part_index[part]
            poses[:, i], observed[:, i] = self.poses[:, k], self.observed[:, k]
            if covariance is not None:
                covariance[:, i] = self.covariance[:, k]
        return PoseObservations(tuple(model.part_names), poses, observed, covariance)

    def frames(self, index: slice | NDArray[np.intp]) -> PoseObservations:
        """A subset of frames (for chunked and parallel scoring)."""
        cov = None if self.covariance is None else self.covariance[index]
        return PoseObservations(self.parts, self.poses[index], self.observed[index], cov)


def _refuse(bad: NDArray[np.bool_], names: tuple[str, ...], problem: str) -> None:
    if bad.any():
        t, k = np.argwhere(bad)[0]
        raise PoseInputError(f"pose of part '{names[k]}' at frame {t} {problem} ({int(bad.sum())} such entries)")
