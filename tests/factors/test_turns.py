"""The pose graph's ``symmetry="turns"``: observed frames reported up to each part's own symmetry
are turned to fit the hypothesis. On a model whose symmetry group holds only the parts' own
turns (three bricks of three types, nothing to swap), it must equal ``"max"``, the enumeration
of that group. ``"representative"`` on the same observations is the control that shows the
turns matter."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, Joint
from factorasm.assembly.modelfile import model_from_dict, resolve_model_path
from factorasm.data.format.observations import PoseObservations
from factorasm.errors import FactorConfigError
from factorasm.factors import PoseGraphFactor
from factorasm.factors.turns import model_turns
from factorasm.geometry.lie import se3_exp
from factorasm.geometry.se3 import rot_z


@pytest.fixture(scope="module")
def three_bricks():
    """A 2x2, a 2x4 and a 2x2 of a second type (same geometry): its group is 4 * 2 * 4 own turns."""
    raw = tomllib.loads(resolve_model_path("duplo_blocks").read_text())
    types = raw["part_types"]
    types["other_2x2"] = types["brick_2x2"]
    raw.update(name="three_bricks", parts={"a": "brick_2x2", "b": "brick_2x4", "c": "other_2x2"})
    raw.pop("part_colors"), raw.pop("factors")
    return model_from_dict(raw)


def _stack(model, shift: int) -> AssemblyState:
    """``a`` on ``b``'s studs ``shift`` studs in from its end, ``c`` on ``a``."""
    pairs = [(1, 1 + shift), (2, 2 + shift), (3, 5 + shift), (4, 6 + shift)]
    joints = [Joint("a", f"anti_stud_{i}", "b", f"stud_{j}") for i, j in pairs]
    joints += [Joint("c", f"anti_stud_{i}", "a", f"stud_{i}") for i in (1, 2, 3, 4)]
    return AssemblyState.from_joints(model, joints)


def _observations(model, state, seed: int, turned: bool, covariance: bool = False,
                  outlier: np.ndarray | None = None) -> PoseObservations:
    """Six frames of the state's part poses at random places, 1 degree and 2 mm of noise, each
    part's frame turned by a random one of its own symmetries (``turned``), one part unseen at
    frame 3; ``outlier`` (4, 4) misplaces part a's detection by it. The covariance is the
    detector's kind: anisotropic in x and y, turned by each brick's yaw (off-diagonal terms)."""
    rng = np.random.default_rng(seed)
    offsets = state.component_poses("b")
    parts = list(model.part_names)
    poses = np.zeros((6, 3, 4, 4))
    for t in range(6):
        X = rot_z(rng.uniform(-np.pi, np.pi))
        X[:3, 3] = rng.uniform(-0.2, 0.2, 3)
        for n, part in enumerate(parts):
            group = model.type_of(part).group
            drawn = group[rng.integers(len(group))].transform  # drawn either way: the same noise follows
            turn = drawn if turned else np.eye(4)
            noise = se3_exp(np.concatenate([rng.normal(0, np.radians(1.0), 3), rng.normal(0, 0.002, 3)]))
            poses[t, n] = X @ offsets[part] @ noise @ turn
            if outlier is not None and part == "a":
                poses[t, n] = poses[t, n] @ outlier
    observed = np.ones((6, 3), dtype=bool)
    observed[3, 1] = False
    spread = np.diag([np.radians(1.0) ** 2, np.radians(2.0) ** 2, np.radians(1.5) ** 2, 0.002 ** 2, 0.004 ** 2,
                      0.003 ** 2])
    yaw = rot_z(0.4)[:3, :3]
    spread[3:, 3:] = yaw @ spread[3:, 3:] @ yaw.T  # off-diagonal x-y terms, as a turned brick's
    return PoseObservations.create(parts, poses, observed, np.tile(spread, (6, 3, 1, 1)) if covariance else None)


@pytest.mark.parametrize("covariance", [False, True], ids=["closed form", "gtsam with turned covariances"])
def test_turns_equals_the_enumeration_of_the_parts_own_turns(three_bricks, covariance) -> None:
    states = [_stack(three_bricks, 0), _stack(three_bricks, 1), AssemblyState.empty(three_bricks)]
    obs = _observations(three_bricks, states[0], seed=3, turned=True, covariance=covariance)
    settings = dict(sigma_rot_deg=1.5, sigma_trans_m=0.003)
    turns = PoseGraphFactor(symmetry="turns", **settings).score(obs, states)
    enumerated = PoseGraphFactor(symmetry="max", **settings).score(obs, states)
    np.testing.assert_allclose(turns, enumerated, rtol=1e-7, atol=1e-6)
    seen = obs.observed[:, 1]  # with b unseen (frame 3), a one-stud shift on b changes nothing seen
    assert (turns[seen, 0] > turns[seen, 1] + 3).all()  # one stud off: the turns cannot rescue it
    np.testing.assert_allclose(turns[~seen, 0], turns[~seen, 1])


def test_a_misregistered_anchor_does_not_turn_the_others_wrong(three_bricks) -> None:
    """Part a, the first seen, is detected 45 degrees and 1 cm off: every anchor is tried, so the
    turns still come within a hair of the enumeration under the route's Cauchy loss."""
    state = _stack(three_bricks, 0)
    misplaced = rot_z(np.radians(45.0))
    misplaced[:3, 3] = [0.01, 0.0, 0.0]
    obs = _observations(three_bricks, state, seed=11, turned=True, covariance=True, outlier=misplaced)
    turns = PoseGraphFactor(symmetry="turns", robust="cauchy").score(obs, [state])[:, 0]
    enumerated = PoseGraphFactor(symmetry="max", robust="cauchy").score(obs, [state])[:, 0]
    assert (turns <= enumerated + 1e-6).all() and (turns >= enumerated - 0.05).all(), turns - enumerated


def test_turned_observations_score_as_unturned_ones_and_the_labelling_alone_fails(three_bricks) -> None:
    state = _stack(three_bricks, 0)
    turned = _observations(three_bricks, state, seed=5, turned=True)
    plain = _observations(three_bricks, state, seed=5, turned=False)
    turns = PoseGraphFactor(symmetry="turns").score(turned, [state])
    baseline = PoseGraphFactor(symmetry="representative").score(plain, [state])
    np.testing.assert_allclose(turns, baseline, rtol=1e-9, atol=1e-9)
    control = PoseGraphFactor(symmetry="representative").score(turned, [state])
    assert (control < baseline - 50).any()  # the frames came turned: the stored labelling misfits


def test_a_symmetry_without_a_transform_is_refused_by_name(three_bricks) -> None:
    raw = tomllib.loads(resolve_model_path("duplo_blocks").read_text())
    grid = raw["part_types"]["brick_2x4"]
    grid["symmetries"] = [{"name": "swap_ends", "permutation": {
        **{f"stud_{i}": f"stud_{9 - i}" for i in range(1, 9)},
        **{f"anti_stud_{i}": f"anti_stud_{9 - i}" for i in range(1, 9)}}}]
    raw.pop("factors")
    with pytest.raises(FactorConfigError, match="brick_2x4.*swap_ends"):
        model_turns(model_from_dict(raw))
