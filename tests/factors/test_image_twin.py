"""The image factor's exact renderer against the blocks twin's frames: two renderers written
apart (the twin's OpenGL rasteriser with its structured-light sensor model, and the factor's
analytic ray caster) must agree on the depth of the bricks at the simulation's true poses,
wherever no hand covers them (median within 1.5 mm; lifted 1 cm, over 8 mm)."""

from __future__ import annotations

import numpy as np
import pytest

from factorasm.data.format.dataset import load_dataset
from factorasm.factors.image import ImageCamera, brick_shapes, render
from tests.conftest import sparse_blocks_twin


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    return sparse_blocks_twin(tmp_path_factory.mktemp("image") / "twin", seed=11, videos=1)


def test_the_ray_caster_reads_the_twins_brick_depths_at_the_true_poses(twin) -> None:
    dataset = load_dataset(twin)
    video = dataset.videos[0]
    truth = np.load(twin / "truth" / f"{video.name}.npz")
    assert truth["frames"].tolist() == video.rgbd.frames.tolist()[: len(truth["frames"])]
    camera = ImageCamera.from_settings(dataset.rgbd, scale=2)
    full = ImageCamera.from_settings(dataset.rgbd)
    shapes = brick_shapes(dataset.model)
    types = [dataset.model.type_of(part).name for part in dataset.model.part_names]
    agreeing, checked = [], 0
    for i in np.linspace(0, len(truth["frames"]) - 1, 4).astype(int):
        image = render(camera, [(shapes[t], pose) for t, pose in zip(types, truth["poses"][i])])
        # each coarse ray passes through (2u + 0.5, 2v + 0.5): the full-resolution pixel (2u + 1, 2v + 1) is
        # half a pixel from it, which only the bricks' edges feel (the median below does not)
        depth = video.rgbd.depth_m(int(i))[1::2, 1::2]
        assert np.allclose(camera.pixel_centres()[0, 0], [0.5, 0.5]) and full.shape == (240, 320)
        seen = (image.brick >= 0) & (depth > 0)
        covered = depth < image.depth - 0.005  # something above the brick: a hand, or a brick in one
        difference = np.abs(depth - image.depth)[seen & ~covered]
        checked += difference.size
        agreeing.append(np.median(difference))
        # the control: the same bricks 1 cm higher disagree by that centimetre
        lifted = [(shapes[t], pose + np.pad([[0.0], [0.0], [0.01]], ((0, 1), (3, 0)))) for t, pose in
                  zip(types, truth["poses"][i])]
        moved = render(camera, lifted)
        both = (moved.brick >= 0) & (depth > 0)
        assert np.median(np.abs(depth - moved.depth)[both]) > 0.008
    assert checked > 1000 and max(agreeing) < 0.0015, agreeing
