"""Validation of observed part poses."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.data.observations import PoseObservations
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
