"""The log-evidence of a rigid component's observed part poses, and its closed form.

Model (per frame, per connected component with parts p, rigid joints): the component has an
unknown pose ``X`` in SE(3), uniform over a declared prior volume ``V = V_trans * 8 pi^2`` (a
workspace box times the volume of SO(3) in exponential coordinates); part ``p`` sits at
``x_p = X T_p`` (``T_p = T_root_p`` from the joints); an observed pose is
``y_p = x_p Exp(e_p)`` with ``e_p ~ N(0, Sigma_p)`` in GTSAM's ``[omega, v]`` tangent order.
The evidence integrates ``X`` out; by Laplace's method about the optimum ``X*``,

    log p(y | component) = -log V - E(X*) - sum_p 1/2 log|2 pi Sigma_p| + 6/2 log 2 pi - 1/2 log|H|

with ``E = 1/2 sum_p r_p^T Sigma_p^-1 r_p``, ``r_p = Log(x_p^-1 y_p)`` and ``H`` the Gauss-Newton
Hessian of ``E`` in the tangent space of ``X``. A component with no observed part has evidence
1 (log 0); an observed single part has exactly ``-log V``. So joining parts trades the prior
volume of a free body for the density of the joint's predicted relative pose: an Occam factor,
which keeps the raw residual from always preferring the state with fewest joints (MacKay,
"Information Theory, Inference, and Learning Algorithms", 2003, ch. 28).

:func:`rigid_component_evidence` evaluates it in closed form for isotropic Gaussian noise,
batched over frames. For ``X*`` it takes, without iterating, the optimum of the coupled
weighted Procrustes problem (the chordal cost)

    min_R,t  sum_p w^R_p / 2 ||R R_p - R_yp||_F^2 + w^t_p ||R a_p + t - b_p||^2
    => R = closest_rotation(sum_p w^R_p / 2 R_yp R_p^T + w^t_p (b_p - b)(a_p - a)^T),
       t = b - R a (weighted centroids a, b)

(Horn, JOSA A 1987; Umeyama, TPAMI 1991, with a rotational term), and evaluates ``E`` and
``H`` there with the geodesic residuals and their Jacobians, ``d r_p / d delta =
-J_l^-1(r_p) Ad(T_p^-1)`` (a perturbation ``X Exp(delta)`` moves part ``p`` by
``Ad(T_p^-1) delta`` on its right), the Jacobian GTSAM's prior factors use too, so that ``H``
is the same matrix. The chordal optimum is not the geodesic one, so ``E(X*)`` is a little
above the minimum and the evidence a little below the exact Laplace value: by at most 2.6e-5
nats where the hypothesis fits (2 degrees, 1 cm; README "Agreement", tested at 5e-5), but
by a median 7-20% of the score where it fits badly and rotation residuals are large
(``tests/test_pose_graph.py``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from factorasm.geometry.se3 import invert
from factorasm.geometry.lie import (
    ad,
    adjoint,
    closest_rotation,
    left_jacobian_inverse_adjoint,
    se3_log,
)

Array = NDArray[np.float64]
SO3_VOLUME = 8.0 * np.pi**2
LOG_2PI = float(np.log(2.0 * np.pi))


def log_prior_volume(translation_volume_m3: float) -> float:
    """``log V`` of a free rigid body: a translation volume (m^3) times SO(3)'s 8 pi^2."""
    return float(np.log(translation_volume_m3) + np.log(SO3_VOLUME))


def information(sigma_rot: float, sigma_trans: float) -> Array:
    """(6,) diagonal information ``1 / sigma^2`` of isotropic noise, ``[omega, v]`` order."""
    return np.array([sigma_rot**-2] * 3 + [sigma_trans**-2] * 3)


def procrustes_start(offsets: Array, poses: Array, observed: NDArray[np.bool_], info: Array) -> Array:
    """(..., T, 4, 4) component poses solving the coupled weighted Procrustes problem above, for
    batches of T problems of n parts that share their offsets: ``poses`` (..., T, n, 4, 4)
    observed (the identity where unobserved, as :class:`PoseObservations` holds them),
    ``observed`` (..., T, n), ``offsets`` (..., 1, n, 4, 4) ``T_root_p`` and ``info`` (6,).
    Where nothing is seen: the identity.

    With ``a_p``, ``b_p`` the offset and observed positions and ``w^R``, ``w^t`` the rotational
    and translational information, the matrix to project is

        sum_{p seen} [R_yp | b_p] diag(w^R/2, w^R/2, w^R/2, w^t) [R_p^T ; a_p^T] - W b a^T

    (``W = w^t * #seen``): the sum over all parts is one (3T x 4n) @ (4n x 3) product per batch,
    the offsets being shared by its frames, less what the unseen parts' identity poses add,
    ``w^R/2 sum_{p unseen} R_p^T``."""
    w_rot, w_trans = info[0], info[3]
    count = observed.sum(axis=-1)
    seen = count > 0
    safe_count = np.where(seen, count, 1)[..., None]
    num_frames, n = poses.shape[-4], poses.shape[-3]
    a = offsets[..., 0, :, :3, 3]  # (..., n, 3)
    a_mean = (observed @ a) / safe_count
    b_mean = (observed[..., None, :] @ poses[..., :3, 3])[..., 0, :] / safe_count
    rows = np.swapaxes(poses[..., :3, :4], -3, -2).reshape(*poses.shape[:-4], 3 * num_frames, 4 * n)
    scale = np.array([w_rot / 2.0] * 3 + [w_trans])[:, None]
    shared = (scale * np.swapaxes(offsets[..., 0, :, :3, :], -1, -2)).reshape(*offsets.shape[:-4], 4 * n, 3)
    matrix = (rows @ shared).reshape(*poses.shape[:-3], 3, 3)
    unseen = (~observed).astype(np.float64) @ np.swapaxes(offsets[..., 0, :, :3, :3], -1, -2).reshape(*offsets.shape[:-4], n, 9)
    matrix -= (w_rot / 2.0) * unseen.reshape(matrix.shape)
    matrix -= (w_trans * count)[..., None, None] * b_mean[..., :, None] * a_mean[..., None, :]
    start = np.zeros((*seen.shape, 4, 4))
    start[..., [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    start[seen, :3, :3] = closest_rotation(matrix[seen])
    start[..., :3, 3] = b_mean - (start[..., :3, :3] @ a_mean[..., None])[..., 0]
    return start


def rigid_component_evidence(
    offsets: Array, poses: Array, observed: NDArray[np.bool_], info: Array, log_volume: float,
) -> Array:
    """(C, T) log-evidence (module docstring) of C same-size components over T frames:
    ``offsets`` (C, 1, n, 4, 4) ``T_root_p``, ``poses`` (C, T, n, 4, 4), ``observed`` (C, T, n),
    ``info`` (6,) the diagonal information of every part's observation noise.

    The optimum is the Procrustes one: at noise-level residuals its log-evidence is within
    2.6e-5 of the exact optimum's (measured; always below it). The Hessian with GTSAM's
    Jacobians ``J_p = -J_l^-1(r_p) A_p`` (``A_p = Ad(T_p^-1)``) is ``H0 + O(r)`` with
    ``H0 = sum_p A_p^T W_p A_p``, and since ``J_l^-1 = I - ad/2 + O(ad^2)``,

        log|H| = log|H0| - sum_p tr(G_p W_p ad(r_p)) + O(r^2),   G_p = A_p H0^-1 A_p^T.

    ``H0`` and the correction's coefficients depend only on the component and on which of its
    parts are seen, so they are formed once per such pattern, not per frame; per frame and part
    only the residual remains. The ``O(r^2)`` left out is about 3e-3 in ``log|H|`` at 2 degrees
    and 1 cm of noise, so where the fit is plausible (whitened energy at most
    ``EXACT_HESSIAN_BELOW`` per seen part, about 17 noise sigmas) ``log|H|`` is computed exactly
    from the Jacobians; beyond, the misfit's energy dwarfs that error.
    """
    pattern_of, component, seen_parts = _patterns(observed)
    adjoints = adjoint(invert(offsets[:, 0]))[component]  # (U, n, 6, 6)
    pattern_weights = seen_parts[..., None] * info  # (U, n, 6)
    stacked = adjoints.reshape(len(component), -1, 6)
    hessian = np.swapaxes(stacked, -1, -2) @ (pattern_weights.reshape(len(component), -1, 1) * stacked)
    hessian[~seen_parts.any(axis=1)] = np.eye(6)
    spread = adjoints @ np.linalg.inv(hessian)[:, None] @ np.swapaxes(adjoints, -1, -2)  # G_p
    coefficients = np.einsum("unij,unj,kji->unk", spread, pattern_weights, _AD_BASIS)  # tr(G_p W_p ad(e_k))
    pattern_log_det = np.linalg.slogdet(hessian)[1]
    num_components, num_frames, n = observed.shape
    evidence = np.empty((num_components, num_frames))
    frames = max(1, BLOCK_ROWS // (num_components * n))
    for block in (slice(t, t + frames) for t in range(0, num_frames, frames)):
        evidence[:, block] = _frame_block_evidence(
            offsets, poses[:, block], observed[:, block], info, log_volume,
            pattern_log_det[pattern_of[:, block]], coefficients[pattern_of[:, block]])
    return evidence


BLOCK_ROWS = 30_000
"""(component x frame x part) rows per pass of :func:`rigid_component_evidence`: its
temporaries stay in cache (measured about 1.5 times faster than one pass over a million)."""


def _frame_block_evidence(offsets: Array, poses: Array, observed: NDArray[np.bool_], info: Array,
                          log_volume: float, log_det_first_order: Array, coefficients: Array) -> Array:
    """(C, T) evidence of one block of frames, given each (component, frame)'s pattern's
    ``log|H0|`` (C, T) and correction coefficients (C, T, n, 6)."""
    pose = procrustes_start(offsets, poses, observed, info)
    residual = se3_log(_relative_poses(pose, offsets, poses))  # r_p, (C, T, n, 6)
    weights = observed[..., None] * info
    energy = 0.5 * (weights * residual**2).sum(axis=(-1, -2))
    log_det = log_det_first_order - (coefficients * residual).sum(axis=(-1, -2))
    count = observed.sum(axis=-1)
    plausible = (count > 0) & (energy <= EXACT_HESSIAN_BELOW * np.maximum(count, 1))
    if plausible.any():
        which = np.nonzero(plausible)
        jacobian = -left_jacobian_inverse_adjoint(residual[which], invert(offsets[which[0], 0]))
        stacked = jacobian.reshape(len(which[0]), -1, 6)
        exact = np.swapaxes(stacked, -1, -2) @ (weights[which].reshape(len(which[0]), -1, 1) * stacked)
        log_det[which] = np.linalg.slogdet(exact)[1]
    normaliser = 0.5 * count * (6 * LOG_2PI - np.log(info).sum())
    evidence = -log_volume - energy - normaliser + 3.0 * LOG_2PI - 0.5 * log_det
    return np.where(count > 0, evidence, 0.0)


def _relative_poses(pose: Array, offsets: Array, poses: Array) -> Array:
    """(C, T, n, 3, 4) upper rows of ``x_p^-1 y_p`` with ``x_p = X T_p``: the predicted part
    poses of ``pose`` (C, T, 4, 4) and ``offsets`` (C, 1, n, 4, 4) as one (4T x 4) @ (4 x 4n)
    product per component, then ``[R_x^T R_y | R_x^T (t_y - t_x)]`` per part."""
    num_components, num_frames, n = poses.shape[:3]
    shared = np.swapaxes(offsets[:, 0], 1, 2).reshape(num_components, 4, 4 * n)  # [T_1 ... T_n]
    predicted = (pose.reshape(num_components, 4 * num_frames, 4) @ shared).reshape(num_components, num_frames, 4, n, 4)
    rotation_t = np.ascontiguousarray(np.moveaxis(predicted[:, :, :3, :, :3], 2, 4))  # (C, T, n, 3, 3) R_x^T
    observed = poses[..., :3, :4].copy()
    observed[..., 3] -= np.moveaxis(predicted[:, :, :3, :, 3], 2, 3)
    return rotation_t @ observed


EXACT_HESSIAN_BELOW = 150.0
"""Whitened energy per seen part below which the Hessian is formed from exact Jacobians."""


def _patterns(observed: NDArray[np.bool_]) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.bool_]]:
    """The distinct (component, seen parts) pairs of a (C, T, n) mask: the (C, T) index of each
    frame's pair, and per pair its component (U,) and seen parts (U, n). Rows are keyed by the
    bytes of the component index and the packed mask, so any n works."""
    num_components, num_frames, size = observed.shape
    component = np.repeat(np.arange(num_components, dtype=np.int64), num_frames)
    packed = np.packbits(observed.reshape(-1, size), axis=1)
    rows = np.ascontiguousarray(np.concatenate([component[:, None].view(np.uint8), packed], axis=1))
    keys = rows.view(np.dtype((np.void, rows.shape[1])))[:, 0]
    _, first, pattern_of = np.unique(keys, return_index=True, return_inverse=True)
    return pattern_of.reshape(num_components, num_frames), component[first], observed.reshape(-1, size)[first]


_AD_BASIS = ad(np.eye(6))
"""(6, 6, 6): ``ad(e_k)``, so that ``ad(r) = sum_k r_k _AD_BASIS[k]``."""
