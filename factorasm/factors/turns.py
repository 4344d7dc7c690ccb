"""Observed part frames turned to fit a hypothesis: the pose graph's ``symmetry="turns"``.

A detector that finds a part by its appearance reports the part's frame only up to the part's
own symmetry. A 2x2 DUPLO brick looks the same turned a quarter round, so its reported frame
is any of four. The detector does tell apart parts that look different, such as bricks of
other colours, even where the model counts them identical. Scoring a hypothesis then means
the best over the observation's frame choices, not over the model's symmetry group (which also
swaps parts). With ``g_p`` ranging over part ``p``'s group ``G_p`` (its transforms
``T_part_turned``, :class:`~factorasm.assembly.parts.SymmetryElement`), the evidence of a component
is ``max_g p(y_p g_p | component)``.

Enumerating the ``prod_p |G_p|`` choices is exponential: 4,096 for the paper's eight bricks, a
GTSAM graph each. So the choice is made directly, per frame:

1. For each seen part ``a`` as the anchor and each of its turns ``g_a``, the component pose is
   ``X = y_a g_a T_root_a^-1``.
2. Every other seen part takes the turn whose rotation lies nearest its prediction
   ``X T_root_p`` (the largest ``trace(R_pred^T R_y R_g)``).
3. Of those ``n |G_a|`` candidates, the one whose pose ``X`` leaves the least energy wins, each
   part's whitened energy capped (:func:`turn_energy_cap`). Every anchor is tried, and the
   energy is taken at the anchor's ``X`` rather than at a joint fit, so one misregistered brick
   neither anchors the others nor pulls the fit: it costs the cap once.

Step 2 picks the turn of the best choice whenever each relative rotation between two observed
parts is off by less than half the smallest turn between them: 45 degrees for the 2x2.
Step 3 picks by a capped energy with the information ``info``, not by the factor's evidence
(its loss, covariances and Hessian), so the two can disagree where the fit is poor. ``tests/factors/test_turns.py`` compares it with enumeration, also with a brick
registered a quarter turn off under the Cauchy loss.

A turned observation's covariance turns with it. ``y g Exp(e') = y Exp(e) g`` gives
``e' = Ad(g^-1) e``, so ``Sigma' = Ad(g^-1) Sigma Ad(g^-1)^T`` in GTSAM's ``[omega, v]`` order.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel
from factorasm.errors import FactorConfigError
from factorasm.geometry.lie import adjoint, se3_log
from factorasm.geometry.se3 import invert

Array = NDArray[np.float64]


def model_turns(model: AssemblyModel) -> Array:
    """(P, M, 4, 4) every part's own symmetry transforms, in model part order, padded to the
    largest group ``M`` with the identity (a repeated choice changes nothing). A symmetry
    declared without geometry (a contact permutation alone) has no transform to turn by: a
    :class:`~factorasm.errors.FactorConfigError` naming the part type."""
    groups = []
    for part in model.part_names:
        part_type = model.type_of(part)
        missing = [element.name for element in part_type.group if element.transform is None]
        if missing and len(part_type.group) > 1:
            raise FactorConfigError(f"symmetry='turns' turns observed frames by each part's symmetry transform, but "
                                    f"part type {part_type.name!r}'s symmetry {missing[0]!r} has none (declare it "
                                    f"with an axis and angle); use symmetry='max'", "symmetry")
        groups.append([np.eye(4)] if len(part_type.group) == 1 else [np.asarray(e.transform) for e in part_type.group])
    size = max(len(group) for group in groups)
    return np.stack([np.stack(group + [np.eye(4)] * (size - len(group))) for group in groups])


def turn_energy_cap(info: Array) -> float:
    """The most one part's whitened energy counts when turns are compared: that of a 45-degree
    rotation residual, ``1/2 w^R (pi/4)^2``. A wrong turn (90 degrees or more) costs at least four
    times as much, so each part's turn is still told apart; one brick registered far off costs
    this once and cannot turn the others."""
    return 0.5 * float(info[0]) * (np.pi / 4) ** 2


def turn_to_hypothesis(offsets: Array, poses: Array, observed: NDArray[np.bool_], turns: Array,
                       info: Array) -> tuple[Array, NDArray[np.intp]]:
    """The observed poses turned to fit each component (module docstring), and the turn chosen.

    ``offsets`` (C, 1, n, 4, 4) ``T_root_p``, ``poses`` (C, T, n, 4, 4), ``observed`` (C, T, n),
    ``turns`` (C, n, M, 4, 4) each part's transforms, ``info`` (6,) the diagonal information the
    fit weighs residuals by. Returns the poses ``y_p g_p`` (C, T, n, 4, 4) and the index of each
    ``g_p`` in ``turns`` (C, T, n); unseen parts keep their pose and turn 0."""
    num_components, num_frames, n = observed.shape
    turned_rotations = poses[:, :, :, None, :3, :3] @ turns[:, None, :, :, :3, :3]  # (C, T, n, M, 3, 3)
    best_energy = np.full((num_components, num_frames), np.inf)
    best_poses, best_choice = poses.copy(), np.zeros((num_components, num_frames, n), dtype=np.intp)
    weights, cap = observed[..., None] * info, turn_energy_cap(info)
    for a in range(n):
        anchored = observed[:, :, a]  # frames where part a is seen and can anchor
        if not anchored.any():
            continue
        anchor_offset_inverse = invert(offsets[:, 0, a])[:, None]  # (C, 1, 4, 4)
        for m in range(turns.shape[2]):
            frame_pose = poses[:, :, a] @ turns[:, a, m][:, None] @ anchor_offset_inverse  # X, (C, T, 4, 4)
            predicted = frame_pose[:, :, None] @ offsets  # (C, T, n, 4, 4)
            alignment = (predicted[:, :, :, None, :3, :3] * turned_rotations).sum(axis=(-1, -2))  # (C, T, n, M)
            choice = np.argmax(alignment, axis=-1)
            choice[:, :, a] = m
            choice = np.where(observed, choice, 0)
            chosen = np.take_along_axis(turns[:, None], choice[..., None, None, None], axis=3)[:, :, :, 0]
            candidate = poses @ chosen
            residual = se3_log(invert(predicted) @ candidate)
            energy = np.minimum(0.5 * (weights * residual ** 2).sum(axis=-1), cap).sum(axis=-1)
            better = anchored & (energy < best_energy)
            best_energy[better] = energy[better]
            best_poses[better], best_choice[better] = candidate[better], choice[better]
    return best_poses, best_choice


def turn_covariance(covariance: Array, turns: Array, choice: NDArray[np.intp]) -> Array:
    """(C, T, n, 6, 6) observation covariances turned with their frames (module docstring):
    ``covariance`` (C, T, n, 6, 6), ``turns`` (C, n, M, 4, 4), ``choice`` (C, T, n)."""
    chosen = np.take_along_axis(turns[:, None], choice[..., None, None, None], axis=3)[:, :, :, 0]
    carry = adjoint(invert(chosen))
    return carry @ covariance @ np.swapaxes(carry, -1, -2)
