"""Simulated part-pose observations of known assembly states (for tests, calibration and
benchmarks of the factors; the full synthetic dataset with its temporal structure lives in
the data issue's twin).

Each frame, each connected component of that frame's true state gets an independent random
pose: a uniformly random rotation (Shoemake, "Uniform random rotations", Graphics Gems III,
1992, via scipy) and a position uniform in a cube of side ``workspace_m``. Part ``p`` is at
``X T_root_p`` and is observed as ``X T_root_p Exp(e)``, ``e ~ N(0, diag(sigma_rot^2 I,
sigma_trans^2 I))`` (GTSAM's ``[omega, v]`` order); each part is missing with probability
``missing`` independently.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from factorasm.assembly import AssemblyState
from factorasm.data.format.observations import PoseObservations
from factorasm.geometry.lie import se3_exp


def simulate_pose_observations(
    states: Sequence[AssemblyState], seed: int, sigma_rot_deg: float = 2.0, sigma_trans_m: float = 0.01,
    missing: float = 0.0, workspace_m: float = 2.0,
) -> PoseObservations:
    """T frames of observed part poses, frame ``t`` showing ``states[t]`` (see the module docstring)."""
    if not 0.0 <= missing < 1.0:
        raise ValueError(f"missing must be in [0, 1), got {missing}")
    rng = np.random.default_rng(seed)
    model = states[0].model
    num_parts = len(model.part_names)
    poses = np.zeros((len(states), num_parts, 4, 4))
    for t, state in enumerate(states):
        for members in state.components:
            world = np.eye(4)
            world[:3, :3] = Rotation.random(random_state=rng).as_matrix()
            world[:3, 3] = rng.uniform(-workspace_m / 2, workspace_m / 2, size=3)
            offsets = state.component_poses(members[0]) if len(members) > 1 else {members[0]: np.eye(4)}
            for part in members:
                noise = np.concatenate([rng.normal(size=3) * np.radians(sigma_rot_deg), rng.normal(size=3) * sigma_trans_m])
                poses[t, model.part_index[part]] = world @ offsets[part] @ se3_exp(noise)
    observed = rng.random((len(states), num_parts)) >= missing
    return PoseObservations.create(model.part_names, poses, observed)
