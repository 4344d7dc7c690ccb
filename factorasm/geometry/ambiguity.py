"""The two-fold pose ambiguity of a planar marker, and choosing the solutions that agree.

A square marker seen under weak perspective fits two poses equally well (Schweighofer and
Pinz, "Robust pose estimation from a planar target", TPAMI 2006; IPPE, Collins and Bartoli,
IJCV 2014): the marker reflected through the plane at its centre that is perpendicular to the
line of sight ``v`` projects to the same image. With ``S = I - 2 v v^T`` its axes become
``(S x, S y, -S z)``, so the second solution is ``R' = S R diag(1, 1, -1)`` at the same
position: the normal mirrored about the line of sight. Detectors (ALVAR, ArUco) return one of
the two, sometimes the wrong one, most often for small, distant markers.

:func:`resolve_flips` picks, per estimate, the solution that agrees with the others, as marker
mappers do with both IPPE solutions. Within a frame, a candidate's *support* is the number of
other markers with a solution near it. Only other *markers* count: the same marker seen by a
second camera a few centimetres away has the same two solutions, so it cannot tell them
apart. A frame where some candidate has support is decided by it; the others (a part seen
through one marker) are decided by continuity: over the frames that observe the part, the
chosen reference poses ``c_t`` minimise

    sum_t min(d(c_{t-1}, c_t), jump) + lambda [c_t is an alternative],

with ``c_t`` in a supported frame restricted to its best-supported candidates (a Viterbi pass
over at most 2K candidates per frame, as a tracker smooths its hypotheses both ways in time).
The cap ``jump`` makes the cost robust: a part that really moved far while unobserved costs
one jump, whichever solution it is seen in, so it is not explained away by flips.
``d`` is position plus rotation angle at 1 m per radian, as the fusion's medoid uses
(:mod:`factorasm.geometry.fusion`). Each estimate then takes whichever of its two solutions
is nearer its frame's reference.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.errors import PoseInputError

Array = NDArray[np.float64]


def planar_pose_alternative(camera_marker: ArrayLike) -> Array:
    """(..., 4, 4) the second solution of (..., 4, 4) ``T_camera_marker`` poses (module docstring)."""
    pose = np.asarray(camera_marker, dtype=np.float64)
    if pose.shape[-2:] != (4, 4):
        raise PoseInputError(f"marker poses must be (..., 4, 4), got {pose.shape}")
    distance = np.linalg.norm(pose[..., :3, 3], axis=-1, keepdims=True)
    if (distance <= 0).any():
        raise PoseInputError("a marker at the camera centre has no line of sight")
    sight = pose[..., :3, 3] / distance
    reflect = np.eye(3) - 2.0 * sight[..., :, None] * sight[..., None, :]
    alternative = pose.copy()
    alternative[..., :3, :3] = reflect @ pose[..., :3, :3] * np.array([1.0, 1.0, -1.0])
    return alternative


def pose_distance(a: Array, b: Array) -> Array:
    """Broadcast distance between (..., 4, 4) poses: metres plus radians of relative rotation."""
    gap_m = np.linalg.norm(a[..., :3, 3] - b[..., :3, 3], axis=-1)
    cosine = (np.einsum("...ij,...ij->...", a[..., :3, :3], b[..., :3, :3]) - 1.0) / 2.0
    return gap_m + np.arccos(np.clip(cosine, -1.0, 1.0))


def resolve_flips(estimates: ArrayLike, alternatives: ArrayLike, valid: ArrayLike, markers: ArrayLike,
                  agree_m: float = 0.1, agree_deg: float = 20.0, alternative_cost: float = 0.5,
                  jump: float = 2.0) -> NDArray[np.bool_]:
    """(T, K) which estimates to replace by their alternative (module docstring).

    ``estimates`` and ``alternatives`` (T, K, 4, 4) are the two solutions of K estimates of one
    rigid body per frame (already in a common frame), ``valid`` (T, K) which are present, and
    ``markers`` (T, K) the marker each comes from. Two candidates from different markers
    *agree* when within ``agree_m`` and ``agree_deg``; ``alternative_cost`` is ``lambda`` and
    ``jump`` the cap (m + rad), so that where nothing argues for a flip the detector's answer
    stands.
    """
    first = np.asarray(estimates, dtype=np.float64)
    second = np.asarray(alternatives, dtype=np.float64)
    present = np.asarray(valid, dtype=bool)
    source = np.asarray(markers)
    if first.shape != second.shape or first.ndim != 4 or present.shape != first.shape[:2] or source.shape != present.shape:
        raise PoseInputError(f"estimates and alternatives must be (T, K, 4, 4) with valid and markers (T, K); "
                             f"got {first.shape}, {second.shape}, {present.shape} and {source.shape}")
    num_frames, num_estimates = present.shape
    candidates = np.stack([first, second], axis=2).reshape(num_frames, 2 * num_estimates, 4, 4)
    usable = np.repeat(present, 2, axis=1)  # (T, 2K)
    support = _support(candidates, usable, np.repeat(source, 2, axis=1), agree_m, agree_deg)
    best = np.where(usable, support, -1).max(axis=1, keepdims=True)
    unary = np.where(np.arange(2 * num_estimates) % 2 == 1, alternative_cost, 0.0) * np.ones((num_frames, 1))
    unary = np.where(usable & ((best == 0) | (support == best)), unary, np.inf)
    observed = np.flatnonzero(present.any(axis=1))
    chosen = np.zeros(num_frames, dtype=np.intp)
    if observed.size:
        chosen[observed] = _smoothest_path(candidates[observed], unary[observed], jump)
    reference = candidates[np.arange(num_frames), chosen]
    distance = pose_distance(candidates, reference[:, None]).reshape(num_frames, num_estimates, 2)
    return present & (distance[..., 1] < distance[..., 0])


def _support(candidates: Array, usable: NDArray[np.bool_], owner: NDArray[np.int64], agree_m: float,
             agree_deg: float) -> NDArray[np.intp]:
    """(T, C) for each candidate, the number of distinct other markers with a candidate that
    agrees with it; ``candidates`` (T, C, 4, 4), ``usable`` and ``owner`` (T, C) their marker."""
    gap_m = np.linalg.norm(candidates[:, :, None, :3, 3] - candidates[:, None, :, :3, 3], axis=-1)
    cosine = (np.einsum("tcij,tdij->tcd", candidates[..., :3, :3], candidates[..., :3, :3]) - 1.0) / 2.0
    agree = (gap_m <= agree_m) & (cosine >= np.cos(np.radians(agree_deg)))  # (T, C, C)
    agree &= (owner[:, :, None] != owner[:, None, :]) & usable[:, None, :] & usable[:, :, None]
    same_marker = owner[:, :, None] == owner[:, None, :]
    by_marker = (agree[:, :, None, :] & same_marker[:, None]).any(axis=3)  # (T, C, C): by d's marker
    first_of_marker = ~np.triu(same_marker & usable[:, :, None], k=1).any(axis=1) & usable  # each marker once
    return (by_marker & first_of_marker[:, None, :]).sum(axis=2)


def _smoothest_path(candidates: Array, unary: Array, jump: float) -> NDArray[np.intp]:
    """(T,) the candidate per frame minimising ``sum unary + sum min(d(c_{t-1}, c_t), jump)``
    (Viterbi); ``candidates`` (T, C, 4, 4), ``unary`` (T, C) with ``inf`` where not allowed."""
    steps = np.minimum(pose_distance(candidates[:-1, :, None], candidates[1:, None, :]), jump)  # (T-1, C, C)
    total = unary[0].copy()
    back = np.zeros(unary.shape, dtype=np.intp)
    for t in range(1, len(unary)):
        through = total[:, None] + steps[t - 1]
        back[t] = np.argmin(through, axis=0)
        total = unary[t] + through[back[t], np.arange(unary.shape[1])]
    path = np.zeros(len(unary), dtype=np.intp)
    path[-1] = np.argmin(total)
    for t in range(len(unary) - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path
