"""Validation of observed part poses."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.data.format.observations import PoseObservations
from factorasm.errors import PoseInputError, RotationProjectedWarning
from factorasm.geometry.lie import se3_exp


def poses(num_frames=3, num_parts=2, seed=0):
    return se3_exp(np.random.default_rng(seed).normal(size=(num_frames, num_parts, 6)))


def test_unobserved_entries_may_be_nan_and_are_replaced():
    array = poses()
    array[1, 0] = np.nan
    obs = PoseObservations.create(["a", "b"], array)
    assert obs.observed.tolist() == [[True, True], [False, True], [True, True]]
    np.testing.assert_array_equal(obs.poses[1, 0], np.eye(4))


def test_nan_where_observed_and_shapes_are_refused_by_frame_and_part():
    array = poses()
    array[2, 1, 0, 3] = np.nan
    with pytest.raises(PoseInputError, match="part 'b' at frame 2 is observed but not finite"):
        PoseObservations.create(["a", "b"], array, np.ones((3, 2), bool))
    with pytest.raises(PoseInputError, match=r"poses must be \(T, N=3, 4, 4\)"):
        PoseObservations.create(["a", "b", "c"], poses())
    with pytest.raises(PoseInputError, match=r"observed must be \(3, 2\)"):
        PoseObservations.create(["a", "b"], poses(), np.ones((3, 3), bool))
    with pytest.raises(PoseInputError, match="repeat"):
        PoseObservations.create(["a", "a"], poses())


def test_nearly_orthonormal_rotations_are_projected_with_a_warning_and_others_refused():
    array = poses()
    array[0, 0, :3, :3] *= 1.001
    with pytest.warns(RotationProjectedWarning, match="1 observed rotations"):
        obs = PoseObservations.create(["a", "b"], array)
    rotation = obs.poses[0, 0, :3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    array[0, 0, :3, :3] *= 1.1
    with pytest.raises(PoseInputError, match="part 'a' at frame 0 has a rotation more than 0.01 from orthonormal"):
        PoseObservations.create(["a", "b"], array)
    mirrored = poses()
    mirrored[1, 1, :3, 0] *= -1
    with pytest.raises(PoseInputError, match="part 'b' at frame 1 has a reflection"):
        PoseObservations.create(["a", "b"], mirrored)
    bad_row = poses()
    bad_row[0, 1, 3, 0] = 0.5
    with pytest.raises(PoseInputError, match="last row"):
        PoseObservations.create(["a", "b"], bad_row)


def test_covariances_must_be_positive_definite():
    cov = np.tile(np.eye(6), (3, 2, 1, 1))
    cov[1, 0] = -np.eye(6)
    with pytest.raises(PoseInputError, match="part 'a' at frame 1 has a covariance that is not positive definite"):
        PoseObservations.create(["a", "b"], poses(), covariance=cov)


def test_model_order_and_unknown_parts(chair):
    array = poses(num_parts=2)
    obs = PoseObservations.create(["seat", "left_side"], array).for_model(chair)
    assert obs.parts == chair.part_names
    np.testing.assert_array_equal(obs.poses[:, chair.part_index["seat"]], array[:, 0])
    assert obs.observed[:, chair.part_index["seat"]].all() and not obs.observed[:, chair.part_index["backrest"]].any()
    with pytest.raises(PoseInputError, match="parts the model 'ikea_chair' lacks: \\['stool'\\]; its parts: left_side"):
        PoseObservations.create(["seat", "stool"], array).for_model(chair)


@pytest.mark.parametrize("deviation, outcome", [
    (5e-7, "kept"), (2e-6, "projected"), (0.0099, "projected"), (0.0101, "refused"),
])
def test_rotations_are_kept_to_1e_6_projected_to_1e_2_and_refused_beyond(deviation, outcome):
    """README, "Bad input": a rotation within 1e-2 of orthonormal (largest entry of
    ``|R^T R - I|``) is replaced by the closest rotation with a warning, one further off is
    refused; within 1e-6 (round-off) it is taken as it is, silently. Scaling ``R`` by ``c``
    gives ``R^T R - I = (c^2 - 1) I``."""
    import warnings

    array = poses()
    original = array[0, 0, :3, :3].copy()
    array[0, 0, :3, :3] *= np.sqrt(1.0 + deviation)
    if outcome == "refused":
        with pytest.raises(PoseInputError, match="part 'a' at frame 0 has a rotation more than 0.01 from"):
            PoseObservations.create(["a", "b"], array)
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        obs = PoseObservations.create(["a", "b"], array)
    projected = [w for w in caught if issubclass(w.category, RotationProjectedWarning)]
    assert len(projected) == (outcome == "projected")
    expected = original if outcome == "projected" else array[0, 0, :3, :3]
    np.testing.assert_allclose(obs.poses[0, 0, :3, :3], expected, atol=1e-12)
