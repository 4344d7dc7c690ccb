"""Blocks states and actions as the sensors tell them apart: by colour, and up to each brick's own turns.

The blocks model declares the 2x2 bricks (and the 2x4 ones) one part type, so its symmetry
classes merge states that differ only by which colour sits where (234 labelled states of the
default twin's keyframed videos fall into 190 classes). The IMUs and the camera tell the colours
apart, and so do the labels, so the blocks experiment compares states physically
(:class:`PhysicalStates`): two states are one when they hold the same rigid components of two or
more bricks, each the same bricks at the same relative poses up to each brick's own turns (a
2x4's half turn, a 2x2's quarter turns), which is
:func:`~factorasm.factors.image.templates.state_key` (the default twin's 234 labelled states are
231 physical ones). The order of the states, which breaks score ties, is by joint count and then
by a digest of that key: a function of the states alone, not of which video showed them first.

An action (:class:`PhysicalActions`) is the difference of two consecutive states, read pair by
pair: the joined pairs of bricks, each with its relative pose (the two-brick key), that the
second state has and the first lacks (added) and the reverse (removed). Labels are numbered in
order of first use; two steps share one when they add and remove the same bricks at the same
relative poses, whatever else the assemblies hold (the paper's ``connect(object_1, object_2,
contact points)``, with the contact points up to the bricks' own turns).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.errors import FactorasmError
from factorasm.evaluation.sequences import action_labels
from factorasm.factors.image import brick_shapes
from factorasm.factors.image.templates import component_key, state_key

PairKey = tuple[tuple[str, str], object]


class PhysicalStates:
    """Distinct physical states (module docstring), each stored as the first member given."""

    def __init__(self, model: AssemblyModel, states: Iterable[AssemblyState]) -> None:
        self.model = model
        self.shapes = brick_shapes(model)
        first: dict[frozenset, AssemblyState] = {}
        for state in states:
            first.setdefault(state_key(state, self.shapes), state)
        order = sorted(first, key=lambda key: (len(first[key].joints), _digest(key)))
        self._states = [first[key] for key in order]
        self._index = {key: k for k, key in enumerate(order)}

    def __len__(self) -> int:
        return len(self._states)

    def __getitem__(self, index: int) -> AssemblyState:
        return self._states[index]

    def __iter__(self):  # noqa: ANN204 - an iterator of states
        return iter(self._states)

    def index(self, state: AssemblyState) -> int:
        """The index of the physical state ``state`` is; a :class:`FactorasmError` if none."""
        try:
            return self._index[state_key(state, self.shapes)]
        except KeyError:
            raise FactorasmError(f"{state} is not one of these {len(self)} physical states") from None


class PhysicalActions:
    """Action labels of steps between :class:`PhysicalStates` (module docstring); the
    ``action_of`` of :func:`~factorasm.evaluation.sequences.action_labels`."""

    def __init__(self, states: PhysicalStates) -> None:
        self.states = states
        self._pairs: dict[int, frozenset[PairKey]] = {}
        self._labels: dict[tuple[frozenset[PairKey], frozenset[PairKey]], int] = {}

    def __len__(self) -> int:
        return len(self._labels)

    def __call__(self, previous: int | None, state: int) -> int:
        before = frozenset() if previous is None else self.joined_pairs(previous)
        after = self.joined_pairs(state)
        return self._labels.setdefault((after - before, before - after), len(self._labels))

    def joined_pairs(self, index: int) -> frozenset[PairKey]:
        """The state's joined pairs of bricks, each with its two-brick key."""
        if index not in self._pairs:
            state = self.states[index]
            by_pair: dict[tuple[str, str], set] = {}
            for joint in state.joints:
                by_pair.setdefault(tuple(sorted(joint.parts)), set()).add(joint)
            self._pairs[index] = frozenset(
                (pair, component_key(AssemblyState(state.model, frozenset(joints)), pair, self.states.shapes))
                for pair, joints in by_pair.items())
        return self._pairs[index]

    def frame_labels(self, state_labels: ArrayLike) -> NDArray[np.int64]:
        """(T,) action labels of a (T,) state labelling (the first segment: the build from empty)."""
        return action_labels(state_labels, self)

    def describe(self, label: int) -> str:
        """The label's added and removed pairs, as text."""
        for (added, removed), value in self._labels.items():
            if value == label:
                return "; ".join([*(f"+{a}-{b}" for (a, b), _ in sorted(added, key=str)),
                                  *(f"-{a}-{b}" for (a, b), _ in sorted(removed, key=str))])
        raise FactorasmError(f"no action label {label}; labels 0..{len(self) - 1}")


def _digest(key: frozenset) -> str:
    return hashlib.sha1(repr(sorted(map(repr, key))).encode()).hexdigest()


def state_indices(states: PhysicalStates, sequence: Sequence[AssemblyState]) -> NDArray[np.intp]:
    """(M,) the index of each state of ``sequence``."""
    return np.array([states.index(s) for s in sequence], dtype=np.intp)
