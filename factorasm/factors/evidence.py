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
batched over frames. The optimum starts from the coupled weighted Procrustes problem

    min_R,t  sum_p w^R_p / 2 ||R R_p - R_yp||_F^2 + w^t_p ||R a_p + t - b_p||^2
    => R = closest_rotation(sum_p w^R_p / 2 R_yp R_p^T + w^t_p (b_p - b)(a_p - a)^T),
       t = b - R a (weighted centroids a, b)

(Horn, JOSA A 1987; Umeyama, TPAMI 1991, with a rotational term), then takes Gauss-Newton
steps on the geodesic residuals, ``d r_p / d delta = -J_l^-1(r_p) Ad(T_p^-1)`` (a perturbation
``X Exp(delta)`` moves part ``p`` by ``Ad(T_p^-1) delta`` on its right), the Jacobian GTSAM's
prior factors use too, so that ``H`` is the same matrix.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from factorasm.geometry.lie import closest_rotation, inverse, left_jacobian_inverse_adjoint, se3_exp, se3_log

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
    """(..., 4, 4) component poses solving the coupled weighted Procrustes problem above, for a
    batch of problems of n parts: ``poses`` (..., n, 4, 4) observed, ``observed`` (..., n),
    ``offsets`` (..., n, 4, 4) ``T_root_p`` and ``info`` (..., n, 6) broadcastable to them.
    Where nothing is seen: the identity."""
    w_rot = observed * info[..., 0]
    w_trans = observed * info[..., 3]
    total = w_trans.sum(axis=-1)
    seen = total > 0
    safe_total = np.where(seen, total, 1.0)[..., None]
    a = np.broadcast_to(offsets[..., :3, 3], poses[..., :3, 3].shape)
    b = poses[..., :3, 3]
    a_mean = (w_trans[..., None, :] @ a)[..., 0, :] / safe_total
    b_mean = (w_trans[..., None, :] @ b)[..., 0, :] / safe_total
    # sum_p w_p R_yp R_p^T as one (3 x 3n) @ (3n x 3) product per problem; likewise the spread.
    n = observed.shape[-1]
    weighted = (w_rot / 2.0)[..., None, None] * poses[..., :3, :3]  # (..., n, 3, 3)
    stacked = np.swapaxes(weighted, -3, -2).reshape(*weighted.shape[:-3], 3, 3 * n)
    offsets_t = np.broadcast_to(np.swapaxes(offsets[..., :3, :3], -1, -2), weighted.shape).reshape(*weighted.shape[:-3], 3 * n, 3)
    rotations = stacked @ offsets_t
    spread = np.swapaxes(w_trans[..., None] * (b - b_mean[..., None, :]), -1, -2) @ (a - a_mean[..., None, :])
    start = np.zeros((*seen.shape, 4, 4))
    start[..., [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    start[seen, :3, :3] = closest_rotation((rotations + spread)[seen])
    start[..., :3, 3] = b_mean - np.einsum("...ij,...j->...i", start[..., :3, :3], a_mean)
    return start


def rigid_component_evidence(
    offsets: Array, poses: Array, observed: NDArray[np.bool_], info: Array, log_volume: float,
    gauss_newton_steps: int = 0,
) -> tuple[Array, Array]:
    """(...,) log-evidence of a batch of rigid-component problems (module docstring) and their
    (..., 4, 4) optima; arrays as in :func:`procrustes_start` (``offsets`` may be (C, 1, n, 4, 4)
    against poses (C, T, n, 4, 4): the per-component products are then formed once).

    The Procrustes start is within about 1e-5 (in log-evidence) of the optimum when residuals
    are at noise level (measured against GTSAM's Levenberg-Marquardt); ``gauss_newton_steps``
    refine it further, which matters only for hypotheses that fit badly anyway."""
    seen = observed.any(axis=-1)
    pose = procrustes_start(offsets, poses, observed, info)
    inverse_offsets = inverse(offsets)  # T_p^-1, whose adjoint is A_p
    weights = observed[..., None] * info  # (..., n, 6)
    for _ in range(gauss_newton_steps):
        residual, jacobian = _linearise(pose, inverse_offsets, poses)
        hessian = _hessian(jacobian, weights, seen)
        gradient = -(np.swapaxes(jacobian, -1, -2) @ (weights * residual)[..., None])[..., 0].sum(axis=-2)
        pose = pose @ se3_exp(np.linalg.solve(hessian, gradient[..., None])[..., 0])
    residual, jacobian = _linearise(pose, inverse_offsets, poses)
    energy = 0.5 * (weights * residual**2).sum(axis=(-1, -2))
    normaliser = 0.5 * (observed * (6 * LOG_2PI - np.log(info).sum(axis=-1))).sum(axis=-1)
    log_det = np.linalg.slogdet(_hessian(jacobian, weights, seen))[1]
    evidence = -log_volume - energy - normaliser + 3.0 * LOG_2PI - 0.5 * log_det
    return np.where(seen, evidence, 0.0), pose


def _linearise(pose: Array, inverse_offsets: Array, poses: Array) -> tuple[Array, Array]:
    """Residuals (..., n, 6) ``r_p = Log((X T_p)^-1 y_p)`` and their Jacobians (..., n, 6, 6)
    ``d r_p / d delta = -J_l^-1(r_p) Ad(T_p^-1)`` for ``X -> X Exp(delta)``."""
    residual = se3_log(inverse_offsets @ (inverse(pose)[..., None, :, :] @ poses))
    return residual, -left_jacobian_inverse_adjoint(residual, inverse_offsets)


def _hessian(jacobian: Array, weights: Array, seen: NDArray[np.bool_]) -> Array:
    """(..., 6, 6) ``sum_p J_p^T W_p J_p`` (identity where nothing is seen)."""
    stacked = jacobian.reshape(*jacobian.shape[:-3], -1, 6)  # (..., 6n, 6)
    hessian = np.swapaxes(stacked, -1, -2) @ (weights.reshape(*weights.shape[:-2], -1, 1) * stacked)
    hessian[~seen] = np.eye(6)
    return hessian
