"""Batched SO(3) and SE(3) maps in GTSAM's convention, for arrays of any leading shape.

Tangent vectors of SE(3) are ``xi = [omega, v]`` (rotation first, as GTSAM's ``Pose3``), with
``Exp(xi) = [Exp(omega), J(omega) v; 0 1]`` and ``J`` the left Jacobian of SO(3), so that
``se3_log(T)`` equals ``gtsam.Pose3.Logmap`` and ``se3_exp`` equals ``gtsam.Pose3.Expmap``
(Barfoot, "State Estimation for Robotics", 2017, Sec. 7.1). The adjoint maps a perturbation on
the right of ``T`` to one on the left: ``T Exp(xi) = Exp(Ad_T xi) T``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]
_SERIES_BELOW = 1e-2


def skew(w: ArrayLike) -> Array:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors."""
    w = np.asarray(w, dtype=np.float64)
    zero = np.zeros(w.shape[:-1])
    return np.stack([
        np.stack([zero, -w[..., 2], w[..., 1]], axis=-1),
        np.stack([w[..., 2], zero, -w[..., 0]], axis=-1),
        np.stack([-w[..., 1], w[..., 0], zero], axis=-1),
    ], axis=-2)


def so3_exp(w: ArrayLike) -> Array:
    """(..., 3, 3) rotations of (..., 3) rotation vectors (Rodrigues:
    ``R = cos t I + (sin t / t) W + ((1 - cos t) / t^2) w w^T``)."""
    w = np.asarray(w, dtype=np.float64)
    theta = np.linalg.norm(w, axis=-1)
    a, _ = _left_jacobian_coefficients(theta)
    small = theta < _SERIES_BELOW
    safe = np.where(small, 1.0, theta)
    sinc = np.where(small, 1.0 - theta**2 / 6.0 + theta**4 / 120.0, np.sin(safe) / safe)
    cos = np.cos(theta)
    rotation = a[..., None, None] * w[..., :, None] * w[..., None, :] + sinc[..., None, None] * skew(w)
    rotation[..., [0, 1, 2], [0, 1, 2]] += cos[..., None]
    return rotation


def so3_log(rotation: ArrayLike) -> Array:
    """(..., 3) rotation vectors (angle in [0, pi]) of (..., 3, 3) rotations:
    ``w = t / (2 sin t) vee(R - R^T)``, and scipy's quaternion route within 0.01 of pi."""
    r = np.asarray(rotation, dtype=np.float64)
    flat = r.reshape(-1, 3, 3)
    out = np.empty((len(flat), 3))
    for block in _blocks(len(flat)):
        out[block] = np.stack(_so3_log_entries(flat[block])[:3], axis=-1)
    return out.reshape(*r.shape[:-2], 3)


def _blocks(size: int) -> list[slice]:
    """Slices of ``_BLOCK`` rows covering ``range(size)``."""
    return [slice(first, first + _BLOCK) for first in range(0, size, _BLOCK)]


_BLOCK = 32_768
"""Rows per pass of the elementwise maps: their dozens of temporaries stay in cache (about twice
as fast as one pass over a million rows, measured)."""


def _so3_log_entries(r: Array) -> tuple[Array, Array, Array, Array]:
    """``(w_x, w_y, w_z, |w|)`` of (B, 3, 3) rotations, each (B,), computed entrywise."""
    cos = np.clip((r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2] - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    small = theta < _SERIES_BELOW
    near_pi = theta > np.pi - _SERIES_BELOW
    safe = np.where(small | near_pi, 1.0, theta)
    t2 = theta * theta
    scale = np.where(small, 0.5 + t2 / 12.0 + 7.0 * t2 * t2 / 720.0, safe / (2.0 * np.sin(safe)))
    wx, wy, wz = scale * (r[:, 2, 1] - r[:, 1, 2]), scale * (r[:, 0, 2] - r[:, 2, 0]), scale * (r[:, 1, 0] - r[:, 0, 1])
    if near_pi.any():
        w = Rotation.from_matrix(r[near_pi]).as_rotvec()
        wx[near_pi], wy[near_pi], wz[near_pi] = w.T
        theta[near_pi] = np.linalg.norm(w, axis=-1)
    return wx, wy, wz, theta


def _left_jacobian_coefficients(theta: Array) -> tuple[Array, Array]:
    """``a = (1 - cos t) / t^2 = 2 sin^2(t/2) / t^2`` and ``b = (t - sin t) / t^3`` (series
    below t = 0.01, where the closed forms lose digits)."""
    small = theta < _SERIES_BELOW
    safe = np.where(small, 1.0, theta)
    t2 = theta**2
    a = np.where(small, 0.5 - t2 / 24.0 + t2**2 / 720.0, 2.0 * np.sin(safe / 2.0) ** 2 / safe**2)
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2**2 / 5040.0, (safe - np.sin(safe)) / safe**3)
    return a, b


def _inverse_jacobian_coefficient(theta: Array) -> Array:
    """``c = (1 - (t/2) cot(t/2)) / t^2`` of ``J^-1 = I - W/2 + c W^2`` (series below 0.01)."""
    small = theta < _SERIES_BELOW
    safe = np.where(small, 1.0, theta)
    t2 = theta**2
    return np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0,
                    (1.0 - (safe / 2.0) / np.tan(safe / 2.0)) / safe**2)


def se3_exp(xi: ArrayLike) -> Array:
    """(..., 4, 4) poses of (..., 6) tangent vectors ``[omega, v]`` (``gtsam.Pose3.Expmap``):
    translation ``J v = v + a w x v + b w x (w x v)``."""
    xi = np.asarray(xi, dtype=np.float64)
    omega, v = xi[..., :3], xi[..., 3:]
    a, b = _left_jacobian_coefficients(np.linalg.norm(omega, axis=-1))
    cross = np.cross(omega, v)
    pose = np.zeros((*xi.shape[:-1], 4, 4))
    pose[..., :3, :3] = so3_exp(omega)
    pose[..., :3, 3] = v + a[..., None] * cross + b[..., None] * np.cross(omega, cross)
    pose[..., 3, 3] = 1.0
    return pose


def se3_log(pose: ArrayLike) -> Array:
    """(..., 6) tangent vectors ``[omega, v]`` of (..., 4, 4) poses, or of their (..., 3, 4)
    upper rows (``gtsam.Pose3.Logmap``): ``v = J^-1 t = t - 1/2 w x t + c w x (w x t)``."""
    pose = np.asarray(pose, dtype=np.float64)
    flat = pose.reshape(-1, *pose.shape[-2:])
    out = np.empty((len(flat), 6))
    for block in _blocks(len(flat)):
        rows = flat[block]
        wx, wy, wz, theta = _so3_log_entries(rows[:, :3, :3])
        c = _inverse_jacobian_coefficient(theta)
        tx, ty, tz = rows[:, 0, 3], rows[:, 1, 3], rows[:, 2, 3]
        cx, cy, cz = wy * tz - wz * ty, wz * tx - wx * tz, wx * ty - wy * tx  # w x t
        out[block] = np.stack([wx, wy, wz,
                               tx - 0.5 * cx + c * (wy * cz - wz * cy),
                               ty - 0.5 * cy + c * (wz * cx - wx * cz),
                               tz - 0.5 * cz + c * (wx * cy - wy * cx)], axis=-1)
    return out.reshape(*pose.shape[:-2], 6)


def adjoint(pose: ArrayLike) -> Array:
    """(..., 6, 6) ``Ad_T = [[R, 0], [t^ R, R]]`` in the ``[omega, v]`` order."""
    pose = np.asarray(pose, dtype=np.float64)
    rotation, translation = pose[..., :3, :3], pose[..., :3, 3]
    out = np.zeros((*pose.shape[:-2], 6, 6))
    out[..., :3, :3] = rotation
    out[..., 3:, 3:] = rotation
    out[..., 3:, :3] = skew(translation) @ rotation
    return out


def ad(xi: ArrayLike) -> Array:
    """(..., 6, 6) ``ad_xi = [[omega^, 0], [v^, omega^]]`` (the Lie bracket as a matrix)."""
    xi = np.asarray(xi, dtype=np.float64)
    w, v = skew(xi[..., :3]), skew(xi[..., 3:])
    out = np.zeros((*xi.shape[:-1], 6, 6))
    out[..., :3, :3] = w
    out[..., 3:, 3:] = w
    out[..., 3:, :3] = v
    return out


def left_jacobian_inverse_adjoint(xi: ArrayLike, pose: ArrayLike) -> Array:
    """(..., 6, 6) ``J_l^-1(xi) Ad(pose)`` with ``J_l^-1(xi) = sum_n B_n / n! ad_xi^n`` (Barfoot
    2017, eq. 7.95) to the ``ad^2`` term: ``Log(Exp(a) Exp(xi)) = xi + J_l^-1(xi) a + O(a^2)``.
    The next term is ``ad^4 / 720``, within ``|xi|^4 / 720`` (1.4e-7 at |xi| = 0.1).

    Formed from 3x3 blocks: with ``W = omega^``, ``V = v^``, ``Ad = [[R, 0], [P, R]]``,
    ``J = I - W/2 + W^2/12`` and ``Q = -V/2 + (V W + W V)/12``, the product is
    ``[[J R, 0], [J P + Q R, J R]]``.
    """
    xi = np.asarray(xi, dtype=np.float64)
    pose = np.asarray(pose, dtype=np.float64)
    omega, v = xi[..., :3], xi[..., 3:]
    # W^2 = w w^T - |w|^2 I and V W + W V = w v^T + v w^T - 2 (w . v) I (a^ b^ = b a^T - (a . b) I).
    so3 = (omega[..., :, None] * omega[..., None, :]) / 12.0 - 0.5 * skew(omega)
    so3[..., range(3), range(3)] += 1.0 - (omega**2).sum(axis=-1)[..., None] / 12.0
    mixed = (omega[..., :, None] * v[..., None, :] + v[..., :, None] * omega[..., None, :]) / 12.0 - 0.5 * skew(v)
    mixed[..., range(3), range(3)] -= (omega * v).sum(axis=-1)[..., None] / 6.0
    rotation = pose[..., :3, :3]
    lower = skew(pose[..., :3, 3]) @ rotation
    out = np.zeros((*np.broadcast_shapes(xi.shape[:-1], pose.shape[:-2]), 6, 6))
    out[..., :3, :3] = so3 @ rotation
    out[..., 3:, 3:] = out[..., :3, :3]
    out[..., 3:, :3] = so3 @ lower + mixed @ rotation
    return out


def closest_rotation(matrix: ArrayLike) -> Array:
    """(..., 3, 3): the rotation nearest each (..., 3, 3) matrix ``M`` in Frobenius norm, i.e.
    ``argmax_R tr(R^T M)`` (orthogonal Procrustes; ``U diag(1, 1, det(U V^T)) V^T`` from the SVD).

    Computed without a decomposition, as the unit quaternion of the largest eigenvalue of
    Horn's symmetric traceless 4x4 matrix ``K(M)`` (Horn, JOSA A 1987): the eigenvalue is the
    largest root of the characteristic quartic ``l^4 + c2 l^2 + c1 l + c0`` (``c2 = -2 |M|_F^2``,
    ``c1 = -8 det M``, ``c0 = det K``) by Newton's method from ``sqrt(3) |M|_F``, above every
    root and on the quartic's convex side, and the eigenvector is a column of the adjugate of
    ``K - l I`` (the "quaternion characteristic polynomial" method of Theobald, Acta Cryst. A
    2005). About 6 times faster than numpy's batched SVD (measured on 300,000 near-rotations). Where the top two eigenvalues nearly
    coincide (``M`` near rank one, where the rotation is ill-determined) the adjugate loses
    digits, so those matrices, and any whose Newton iteration has not converged, take the SVD.
    """
    m = np.asarray(matrix, dtype=np.float64)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    out = np.empty_like(m)
    for first in range(0, len(m), _HORN_CHUNK):
        block = slice(first, first + _HORN_CHUNK)
        out[block], reliable = _horn_rotation(m[block])
        if not reliable.all():
            out[block][~reliable] = _svd_rotation(m[block][~reliable])
    return out.reshape(*shape, 3, 3)


_HORN_CHUNK = 16_384
"""Matrices per pass of the quaternion method: its ~300 elementwise steps stay in cache."""


def _svd_rotation(matrix: Array) -> Array:
    """(B, 3, 3) closest rotations from the SVD ``U diag(1, 1, det(U V^T)) V^T``."""
    u, _, vt = np.linalg.svd(matrix)
    sign = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= np.where(sign == 0, 1.0, sign)[..., None]
    return u @ vt


def _horn_rotation(m: Array, newton_steps: int = 40) -> tuple[Array, NDArray[np.bool_]]:
    """(B, 3, 3) rotations maximising ``tr(R^T M)`` by the quaternion method of
    :func:`closest_rotation`, and (B,) whether each is reliable (converged, well separated)."""
    # Horn's S = M^T: S_ab = m[b, a].
    sxx, sxy, sxz = m[:, 0, 0], m[:, 1, 0], m[:, 2, 0]
    syx, syy, syz = m[:, 0, 1], m[:, 1, 1], m[:, 2, 1]
    szx, szy, szz = m[:, 0, 2], m[:, 1, 2], m[:, 2, 2]
    k = [[sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
         [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
         [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
         [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz]]
    norm2 = (m**2).sum(axis=(-1, -2))
    c2 = -2.0 * norm2
    c1 = -8.0 * (sxx * (syy * szz - syz * szy) - sxy * (syx * szz - syz * szx) + sxz * (syx * szy - syy * szx))
    c0 = _determinant(k)
    root = np.sqrt(3.0 * norm2)
    converged = np.zeros(len(m), dtype=bool)
    for _ in range(newton_steps):
        value = ((root**2 + c2) * root + c1) * root + c0
        slope = (4.0 * root**2 + 2.0 * c2) * root + c1
        step = np.divide(value, slope, out=np.zeros_like(value), where=slope > 0)
        root = root - step
        converged = np.abs(step) <= 1e-13 * np.maximum(root, 1e-300)
        if converged.all():
            break
    shifted = [[k[i][j] - root if i == j else k[i][j] for j in range(4)] for i in range(4)]
    # K - l I is negative semidefinite of rank three, so its adjugate is -kappa q q^T with
    # kappa = prod_i (l - l_i) = p'(l) > 0: any column is q up to scale, and one with
    # q_j^2 >= 1/8 keeps all but a few digits. Columns 0 and 1 need only the minors of rows
    # 2-3, and most matrices have q_0 or q_1 large enough; the rest also try columns 2 and 3.
    kappa = (4.0 * root**2 + 2.0 * c2) * root + c1
    q, largest = _best_adjugate_column(shifted, (0, 1))
    weak = largest < kappa / 8.0
    if weak.any():
        q_rest, largest_rest = _best_adjugate_column([[entry[weak] for entry in row] for row in shifted], (2, 3))
        better = largest_rest > largest[weak]
        q[weak] = np.where(better[:, None], q_rest, q[weak])
    scale = np.maximum(norm2, 1e-300) ** 1.5
    reliable = converged & (kappa > _SEPARATED * scale) & (norm2 > 0)
    q = q / np.linalg.norm(np.where(reliable[:, None], q, 1.0), axis=-1, keepdims=True)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    rotation = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)
    return rotation, reliable


_SEPARATED = 1e-4
"""Smallest ``kappa = prod_i (l_max - l_i)``, relative to ``|M|_F^3``, at which the top
eigenvalue is separated enough for the adjugate's column to carry full precision."""


def _best_adjugate_column(a: list[list[Array]], which: tuple[int, int]) -> tuple[Array, Array]:
    """(B, 4) the one of adjugate columns ``which`` with the larger ``-diagonal`` entry, and that
    entry (B,), for matrices whose adjugate is negative semidefinite of rank one."""
    first, second = _adjugate_columns(a, which)
    diagonal_first, diagonal_second = -first[which[0]], -second[which[1]]
    take_first = diagonal_first >= diagonal_second
    q = np.where(take_first[:, None], np.stack(first, axis=-1), np.stack(second, axis=-1))
    return q, np.maximum(diagonal_first, diagonal_second)


def _row_minors(a: list[list[Array]], top: int) -> list[Array]:
    """The six 2x2 minors of rows ``top`` and ``top + 1`` of 4x4 matrices given entrywise, in
    the column pairs (0,1), (0,2), (0,3), (1,2), (1,3), (2,3)."""
    r, s = a[top], a[top + 1]
    return [r[i] * s[j] - s[i] * r[j] for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))]


def _determinant(a: list[list[Array]]) -> Array:
    """Determinants of 4x4 matrices given entrywise (``a[i][j]`` (B,)), by Laplace expansion in
    the complementary 2x2 minors of rows 0-1 and rows 2-3."""
    s, c = _row_minors(a, 0), _row_minors(a, 2)
    return s[0] * c[5] - s[1] * c[4] + s[2] * c[3] + s[3] * c[2] - s[4] * c[1] + s[5] * c[0]


def _adjugate_columns(a: list[list[Array]], which: tuple[int, int]) -> list[list[Array]]:
    """Columns ``(0, 1)`` or ``(2, 3)`` of the adjugates of 4x4 matrices given entrywise, each
    as four (B,) arrays: cofactors expanded in the minors of the other two rows."""
    if which == (0, 1):
        c, r, s = _row_minors(a, 2), a[0], a[1]
        return [[s[1] * c[5] - s[2] * c[4] + s[3] * c[3], -s[0] * c[5] + s[2] * c[2] - s[3] * c[1],
                 s[0] * c[4] - s[1] * c[2] + s[3] * c[0], -s[0] * c[3] + s[1] * c[1] - s[2] * c[0]],
                [-r[1] * c[5] + r[2] * c[4] - r[3] * c[3], r[0] * c[5] - r[2] * c[2] + r[3] * c[1],
                 -r[0] * c[4] + r[1] * c[2] - r[3] * c[0], r[0] * c[3] - r[1] * c[1] + r[2] * c[0]]]
    m, r, s = _row_minors(a, 0), a[2], a[3]
    return [[s[1] * m[5] - s[2] * m[4] + s[3] * m[3], -s[0] * m[5] + s[2] * m[2] - s[3] * m[1],
             s[0] * m[4] - s[1] * m[2] + s[3] * m[0], -s[0] * m[3] + s[1] * m[1] - s[2] * m[0]],
            [-r[1] * m[5] + r[2] * m[4] - r[3] * m[3], r[0] * m[5] - r[2] * m[2] + r[3] * m[1],
             -r[0] * m[4] + r[1] * m[2] - r[3] * m[0], r[0] * m[3] - r[1] * m[1] + r[2] * m[0]]]


def chordal_mean(rotations: ArrayLike, weights: ArrayLike) -> Array:
    """(..., 3, 3) weighted L2 chordal mean of (..., K, 3, 3) rotations with (..., K) weights
    >= 0: ``argmin_R sum_k w_k ||R - R_k||_F^2 = closest_rotation(sum_k w_k R_k)`` (Hartley,
    Trumpf, Dai & Li, "Rotation averaging", IJCV 2013, Sec. 5.3)."""
    r = np.asarray(rotations, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    return closest_rotation(np.einsum("...k,...kij->...ij", w, r))
