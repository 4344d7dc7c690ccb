"""Action labels for state sequences: the difference of consecutive assembly segments.

The paper (Jones et al., Sec. V) scores action sequences obtained "by taking the difference of
consecutive assembly segments". Here a predicted or true labelling over a
:class:`~factorasm.assembly.StateVocabulary` is turned into frame-wise *action* labels, so
every metric of :mod:`factorasm.evaluation.metrics` exists for both sequences
(:func:`assembly_and_action_report`).
"""

from __future__ import annotations

from collections.abc import Iterator

from numpy.typing import ArrayLike

from factorasm.assembly import Action, AssemblyState, StateVocabulary, feasible_connections
from factorasm.assembly.symmetry import CanonicalKey
from factorasm.evaluation.metrics import action_labels, video_report

ActionKey = tuple[str, CanonicalKey, CanonicalKey]


class ActionVocabulary:
    """Integer labels for the steps between states of a vocabulary, equal up to symmetry.

    The step ``i -> j`` (``i = None``: from the empty assembly) is the action ``a`` with
    ``a(vocab[i])`` equivalent to ``vocab[j]``, looked for among the single connections feasible
    from ``vocab[i]`` and the single-edge disconnections (every joint between two parts); when
    ``j`` is not one such action away, it is ``vocab[j] - vocab[i]`` (a compound action between
    the stored representatives). An action's label is its kind with the canonical keys of its
    added and of its removed joints, each read as a stand-alone state: connecting the left side
    to either of the two identical beams is one label. Labels are numbered in order of first use.
    """

    def __init__(self, states: StateVocabulary) -> None:
        self.states = states
        self._steps: dict[tuple[int | None, int], int] = {}
        self._labels: dict[ActionKey, int] = {}
        self._actions: list[Action] = []

    def __len__(self) -> int:
        return len(self._actions)

    def __getitem__(self, label: int) -> Action:
        """The first action seen with this label (a representative)."""
        return self._actions[label]

    def __call__(self, previous: int | None, state: int) -> int:
        """The label of the step ``previous -> state`` (the ``action_of`` of :func:`action_labels`)."""
        if (previous, state) not in self._steps:
            action = self.step(previous, state)
            key = self.key(action)
            if key not in self._labels:
                self._labels[key] = len(self._actions)
                self._actions.append(action)
            self._steps[previous, state] = self._labels[key]
        return self._steps[previous, state]

    def step(self, previous: int | None, state: int) -> Action:
        """The action from ``vocab[previous]`` (empty if ``None``) to a state equivalent to ``vocab[state]``."""
        model = self.states.model
        before = AssemblyState.empty(model) if previous is None else self.states[previous]
        after = self.states[state]
        target = after.canonical_key()
        for action, successor in single_steps(before):
            if successor.canonical_key() == target:
                return action
        return after - before

    def key(self, action: Action) -> ActionKey:
        """The symmetry-invariant identity of an action (see the class docstring)."""
        model = self.states.model
        return (action.kind, AssemblyState(model, action.added).canonical_key(),
                AssemblyState(model, action.removed).canonical_key())

    def frame_labels(self, state_labels: ArrayLike) -> ArrayLike:
        """(T,) action labels of a (T,) state labelling; the first segment gets ``(None, s_0)``."""
        return action_labels(state_labels, self)


def single_steps(state: AssemblyState) -> Iterator[tuple[Action, AssemblyState]]:
    """Single-edge connections and disconnections of ``state``, with the states they lead to."""
    yield from feasible_connections(state)
    by_edge: dict[tuple[str, str], list] = {}
    for joint in state.joints:
        by_edge.setdefault(joint.parts, []).append(joint)
    for joints in by_edge.values():
        action = Action.disconnect(state.model, joints)
        yield action, action.apply(state)


def assembly_and_action_report(
    predicted: ArrayLike, true: ArrayLike, actions: ActionVocabulary, background: int | None = None,
) -> dict[str, dict[str, float]]:
    """Every metric of :func:`video_report` for the state labels (``"assembly"``) and for the
    action labels derived from them (``"action"``), as in the paper's tables."""
    return {
        "assembly": video_report(predicted, true, background),
        "action": video_report(actions.frame_labels(predicted), actions.frame_labels(true)),
    }
