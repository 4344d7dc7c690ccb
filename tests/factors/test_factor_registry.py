"""The paper's pairwise feature, factor registration from model files and notebooks, workers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from factorasm.assembly import AssemblyState, load_model, model_from_dict
from factorasm.assembly.labels import parse_paper_label, state_sequence
from factorasm.data.format.observations import PoseObservations
from factorasm.twins.common.simulated_poses import simulate_pose_observations
from factorasm.errors import FactorConfigError, ModelFileError
from factorasm.factors import (
    FACTORS,
    Factor,
    PairwiseTranslationFactor,
    factors_from_model,
    make_factor,
    register_factor,
)
from factorasm.factors.parallel import ParallelScorer
from factorasm.geometry.se3 import make_pose
from tests.conftest import CHAIR_BUILD, ROOT


def chair_build(chair):
    rows = [parse_paper_label(text, start=float(i), end=i + 0.5) for i, text in enumerate(CHAIR_BUILD)]
    return state_sequence(rows, chair)


def test_pairwise_feature_by_hand(chair):
    one_joint = chair_build(chair)[1]  # left_side - front_beam
    offset = one_joint.relative_pose("left_side", "front_beam")
    poses = np.tile(np.eye(4), (1, 6, 1, 1))
    poses[0, chair.part_index["front_beam"]] = offset @ make_pose(translation=[0.03, 0.04, 0.0])  # 5 cm off
    observed = np.zeros((1, 6), bool)
    observed[0, [chair.part_index["left_side"], chair.part_index["front_beam"], chair.part_index["seat"]]] = True
    obs = PoseObservations.create(chair.part_names, poses, observed)
    factor = PairwiseTranslationFactor(lam=10.0, alpha=2.0, symmetry="representative")
    scores = factor.score(obs, [AssemblyState.empty(chair), one_joint])
    # Three observed pairs. Empty: 3 unjoined pairs. One joint: lambda * 0.05 + 2 unjoined.
    expected_shift = np.linalg.norm(offset[:3, :3] @ [0.03, 0.04, 0.0])
    np.testing.assert_allclose(scores[0], [-3 * 2.0, -(10.0 * expected_shift + 2 * 2.0)], atol=1e-12)


def test_model_file_factors_and_their_errors(chair, tmp_path):
    factors = factors_from_model(chair)
    assert set(factors) == {"pose_graph", "pairwise_translation"}
    assert factors["pairwise_translation"].alpha == 2.0
    raw = (ROOT / "models" / "ikea_chair.toml").read_text()
    for table, expected in (
        ("[factors.nope]\nx = 1\n", "key 'factors.nope': unknown factor 'nope'; registered:"),
        ("[factors.pose_graph]\nsigma = 1.0\n", "key 'factors.pose_graph.sigma': factor 'pose_graph' has no parameter 'sigma'"),
        ("[factors.pose_graph]\njoints = 'hinged'\n", "key 'factors.pose_graph.joints': joints must be one of"),
        ("[factors.pose_graph]\nsigma_rot_deg = [1, 2]\n",
         "key 'factors.pose_graph.sigma_rot_deg': sigma_rot_deg must be a finite number > 0, got [1, 2]"),
        ("[factors.pose_graph]\nsigma_rot_deg = [[1], 2]\n",
         "key 'factors.pose_graph.sigma_rot_deg': must be a number, string, boolean, an array of them or a table"),
        ("[factors.pose_graph.nested]\ndeeper = [{a = 1}]\n",
         "key 'factors.pose_graph.nested.deeper': must be a number, string, boolean, an array of them or a table"),
    ):
        path = tmp_path / "m.toml"
        path.write_text(raw.split("# ---------------------------------------------------------------- observation")[0]
                        .split("[factors.")[0] + table)
        with pytest.raises(ModelFileError, match=expected.replace("[", r"\[").replace("(", r"\(")):
            factors_from_model(load_model(path))


def test_a_notebook_registers_its_own_factor_in_a_few_lines(chair):
    @register_factor
    @dataclass
    class CountJoints(Factor):
        name: ClassVar[str] = "count_joints_test"
        per_joint: float = 1.0

        def score(self, observations, states):
            return np.tile([self.per_joint * len(s.joints) for s in states], (observations.num_frames, 1))

    try:
        factor = make_factor("count_joints_test", {"per_joint": 0.5})
        obs = simulate_pose_observations(chair_build(chair)[:2], seed=0)
        assert factor.score(obs, chair_build(chair)[:3]).tolist() == [[0.0, 0.5, 1.0]] * 2
        with pytest.raises(FactorConfigError, match="already registered"):
            register_factor(dataclass(type("Other", (CountJoints,), {"name": "count_joints_test"})))
        rerun = dataclass(type("CountJoints", (Factor,), {  # the same definition again: a cell run twice
            "__qualname__": CountJoints.__qualname__, "__module__": CountJoints.__module__,
            "__annotations__": {"per_joint": float}, "per_joint": 3.0, "name": "count_joints_test",
            "score": CountJoints.score}))
        assert register_factor(rerun) is rerun and FACTORS["count_joints_test"] is rerun
        spec = model_from_dict({"name": "m", "parts": {"a": "t"}, "part_types": {"t": {"contacts": {}}},
                                "factors": {"count_joints_test": {"per_joint": 2.0}}})
        assert factors_from_model(spec)["count_joints_test"].per_joint == 2.0
    finally:
        FACTORS.pop("count_joints_test")
    with pytest.raises(TypeError, match="dataclass subclassing"):
        register_factor(int)


def test_two_workers_give_the_serial_scores(chair):
    states = chair_build(chair)
    obs = simulate_pose_observations([states[k % 9] for k in range(7)], seed=5, missing=0.2)
    factor = make_factor("pose_graph")
    with ParallelScorer(2) as pool:
        np.testing.assert_array_equal(pool.score(factor, obs, states), factor.score(obs, states))


PLUGIN = """
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from factorasm.factors import Factor, register_factor


@register_factor
@dataclass
class NearParts(Factor):
    \"\"\"Each joint of a state whose two parts are both observed scores minus their distance.\"\"\"

    name: ClassVar[str] = "near_parts"
    per_metre: float = 5.0

    def score(self, observations, states):
        model = states[0].model
        obs = observations.for_model(model)
        position = obs.poses[..., :3, 3]
        scores = np.zeros((obs.num_frames, len(states)))
        for s, state in enumerate(states):
            for a, b in state.edges:
                i, j = model.part_index[a], model.part_index[b]
                both = obs.observed[:, i] & obs.observed[:, j]
                gap = np.linalg.norm(position[:, i] - position[:, j], axis=1)
                scores[:, s] -= np.where(both, self.per_metre * gap, 0.0)
        return scores
"""


def test_a_plugin_file_brings_its_factor_to_crossval_and_its_workers(tmp_path, monkeypatch):
    """What ``factorasm crossval COPY.toml --plugin myfactor.py --factor near_parts --workers 2``
    runs: the plugin loaded, then the cross-validation on two spawned workers (they import the
    plugin to unpickle the factor). Without the plugin the model file's factor is refused."""
    import sys

    from factorasm.executors import make_executor
    from factorasm.experiments.crossval_runs import crossval
    from factorasm.factors.plugins import load_plugin
    from factorasm.twins import TwinConfig, simulate_ikea_chair

    plugin = tmp_path / "myfactor.py"
    plugin.write_text(PLUGIN)
    model = tmp_path / "chair_near.toml"
    model.write_text((ROOT / "models" / "ikea_chair.toml").read_text() + "\n[factors.near_parts]\nper_metre = 4.0\n")
    data = simulate_ikea_chair(tmp_path / "twin", seed=2, config=TwinConfig(participants=1))
    monkeypatch.setattr(sys, "path", list(sys.path))  # load_plugin puts the plugin's folder on it
    try:
        with pytest.raises(ModelFileError, match="unknown factor 'near_parts'.*pass --plugin FILE.py"):
            crossval(model, data, tmp_path / "without", factor="near_parts", plots=False)
        assert not (tmp_path / "without").exists()
        assert load_plugin(str(plugin)).__file__ == str(plugin) and "near_parts" in FACTORS
        with make_executor("local", 2) as executor:
            runs = crossval(model, data, tmp_path / "run", factor="near_parts", plots=False, executor=executor)
        assert runs.cells == {"near_parts": {0: tmp_path / "run"}} and "assembly" in runs.text()
        assert (tmp_path / "run" / "summary.csv").exists()
        with pytest.raises(FactorConfigError, match="plugin 'no_such_plugin_module': no such file or module"):
            load_plugin("no_such_plugin_module")
    finally:
        FACTORS.pop("near_parts", None)
        sys.modules.pop("myfactor", None)
