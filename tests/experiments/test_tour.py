"""``demo`` and ``states`` as functions: the algebra tour and the reachable states of a model."""

from __future__ import annotations

from factorasm.experiments.tour import algebra_tour, reachable_summary


def test_the_reachable_summary_counts_states_by_joints_within_its_bounds():
    bounded = reachable_summary("ikea_chair", max_states=50)
    assert bounded["states"] == 50 == sum(bounded["by_joint_count"].values())
    assert bounded["by_joint_count"]["0"] == 1 and bounded["by_joint_count"]["1"] == 10  # the empty state, 10 first joints
    assert bounded["bounded_by"] == {"max_states": 50, "max_actions": None} and bounded["model"] == "ikea_chair"
    near = reachable_summary("ikea_chair", max_actions=2)
    assert set(near["by_joint_count"]) == {"0", "1", "2"} and near["states"] == 1 + 10 + 61  # README's 1, 10, 61


def test_the_tour_replays_the_chairs_build_as_state_differences():
    lines = algebra_tour("ikea_chair")
    steps = [line for line in lines if " s" in line and "== label" in line]
    assert len(steps) == 8 and not [line for line in lines if "!= label" in line]
