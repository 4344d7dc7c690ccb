"""State vocabularies: index <-> canonical assembly state, and reachable-state enumeration.

A symmetry class of states has many labelled members (identical parts swapped, symmetric parts
turned); a vocabulary stores one of them, its *representative*. Where the representative must
not depend on where a state was first seen (cross-validation: not on a test video's labels),
use :func:`canonical_form` (the orbit's least member) or the reachable enumeration's
(:meth:`StateVocabulary.from_reachable`), both functions of the model alone.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from factorasm.assembly.actions import Action
from factorasm.assembly.joints import Joint
from factorasm.assembly.model import AssemblyModel
from factorasm.assembly.state import AssemblyState
from factorasm.assembly.symmetry import CanonicalKey, state_variants
from factorasm.errors import AssemblyError, OutOfVocabularyError


class StateVocabulary:
    """A bijection between integer indices and assembly states up to symmetry.

    ``vocab.index(state)`` finds any state equivalent to a stored one; ``vocab[i]`` returns
    the stored representative (the first state added for that class).
    """

    def __init__(self, model: AssemblyModel, states: Iterable[AssemblyState] = ()) -> None:
        self.model = model
        self._states: list[AssemblyState] = []
        self._index: dict[CanonicalKey, int] = {}
        for state in states:
            self.add(state)

    def add(self, state: AssemblyState) -> int:
        """Index of ``state``'s class, adding it (as the representative) if new."""
        if state.model.fingerprint != self.model.fingerprint:
            raise ValueError(f"state of model '{state.model.name}', vocabulary of '{self.model.name}'")
        key = state.canonical_key()
        if key not in self._index:
            self._index[key] = len(self._states)
            self._states.append(state)
        return self._index[key]

    def index(self, state: AssemblyState) -> int:
        """Index of ``state``'s class; ``OutOfVocabularyError`` if the vocabulary lacks it."""
        try:
            return self._index[state.canonical_key()]
        except KeyError:
            raise OutOfVocabularyError(
                f"{state} is not in this vocabulary of {len(self)} states"
            ) from None

    def __contains__(self, state: object) -> bool:
        return isinstance(state, AssemblyState) and state.canonical_key() in self._index

    def __getitem__(self, index: int) -> AssemblyState:
        return self._states[index]

    def __len__(self) -> int:
        return len(self._states)

    def __iter__(self) -> Iterator[AssemblyState]:
        return iter(self._states)

    @classmethod
    def from_sequences(
        cls, model: AssemblyModel, sequences: Iterable[Sequence[AssemblyState]]
    ) -> StateVocabulary:
        """Vocabulary of every state attested in ``sequences``, in order of first appearance."""
        vocab = cls(model)
        for sequence in sequences:
            for state in sequence:
                vocab.add(state)
        return vocab

    @classmethod
    def canonical(cls, model: AssemblyModel, states: Iterable[AssemblyState]) -> StateVocabulary:
        """Vocabulary of the classes of ``states``, each stored as its :func:`canonical_form`,
        indexed in :func:`state_order_key` order: index and representative are functions of
        the set of classes alone (not of the order, labelling or multiplicity of ``states``)."""
        forms: dict[frozenset[Joint], AssemblyState] = {}
        seen: set[CanonicalKey] = set()
        for state in states:
            key = state.canonical_key()
            if key not in seen:
                seen.add(key)
                form = canonical_form(state)
                forms[form.joints] = form
        return cls(model, sorted(forms.values(), key=state_order_key))

    @classmethod
    def from_reachable(
        cls, model: AssemblyModel, max_states: int | None = None, max_actions: int | None = None
    ) -> StateVocabulary:
        """Vocabulary of the states reachable from the empty one (see :func:`reachable_states`)."""
        return cls(model, reachable_states(model, max_states=max_states, max_actions=max_actions))

    # ------------------------------------------------------------- persistence
    def to_json(self, path: str | Path) -> None:
        """Write the representatives (one joint list per index) and the model fingerprint."""
        payload = {
            "model": self.model.name,
            "model_fingerprint": self.model.fingerprint,
            "states": [
                [[j.part_a, j.contact_a, j.part_b, j.contact_b, j.twist_deg] for j in state]
                for state in self._states
            ],
        }
        Path(path).write_text(json.dumps(payload, indent=1))

    @classmethod
    def from_json(cls, model: AssemblyModel, path: str | Path) -> StateVocabulary:
        """Read a vocabulary written by :meth:`to_json`; refuses one made for another model."""
        payload = json.loads(Path(path).read_text())
        if payload.get("model_fingerprint") != model.fingerprint:
            raise ValueError(
                f"{path}: vocabulary was built for model '{payload.get('model')}' "
                f"(fingerprint {payload.get('model_fingerprint')}), not '{model.name}' "
                f"({model.fingerprint})"
            )
        return cls(
            model,
            (AssemblyState.from_joints(model, (Joint(*row) for row in joints)) for joints in payload["states"]),
        )


def state_order_key(state: AssemblyState) -> tuple[int, tuple[Joint, ...]]:
    """A total order on labelled states: fewer joints first, then the sorted joint lists
    compared lexicographically (a joint compares as its (part_a, contact_a, part_b, contact_b,
    twist_deg) tuple)."""
    return len(state.joints), tuple(sorted(state.joints))


def canonical_form(state: AssemblyState, max_group_size: int = 100_000) -> AssemblyState:
    """The least member of ``state``'s symmetry class under :func:`state_order_key`.

    Equivalent states have one orbit (:func:`~factorasm.assembly.symmetry.state_variants`), so
    they share one canonical form: a representative that depends on the model alone. Costs one
    relabelling per element of the symmetry group G; raises ``ValueError`` when
    ``|G| > max_group_size``.
    """
    return min(state_variants(state, max_group_size), key=state_order_key)


def feasible_connections(state: AssemblyState) -> Iterator[tuple[Action, AssemblyState]]:
    """Every single-edge connect action feasible from ``state``, with the state it leads to.

    One candidate per (free contact, free contact of another part, allowed twist) whose kinds
    mate; candidates that engage the same joint set are yielded once. Infeasible ones (an
    engaged contact already taken, a cycle that cannot close) are skipped.
    """
    model = state.model
    free = [
        (part, contact)
        for part in model.part_names
        for contact in model.type_of(part).contacts
        if state.occupant(part, contact.name) is None
    ]
    seen: set[frozenset[Joint]] = set()
    for i, (part_a, contact_a) in enumerate(free):
        for part_b, contact_b in free[i + 1:]:
            if part_a == part_b:
                continue
            rule = model.rule_for(contact_a.kind, contact_b.kind)
            if rule is None:
                continue
            for twist in rule.twists_deg:
                joints = model.engaged_joints(Joint(part_a, contact_a.name, part_b, contact_b.name, twist))
                if joints in seen:
                    continue
                seen.add(joints)
                action = Action(model, added=joints)
                try:
                    successor = action.apply(state)
                except AssemblyError:
                    continue
                yield action, successor


def reachable_states(
    model: AssemblyModel, max_states: int | None = None, max_actions: int | None = None
) -> Iterator[AssemblyState]:
    """States reachable from the empty state by single-edge connect actions, up to symmetry.

    Breadth-first and lazy: yields one representative per equivalence class, in order of the
    fewest actions needed, stopping after ``max_states`` states or beyond ``max_actions``
    actions. Disconnect actions reach nothing new: validity (free contacts, closable cycles)
    holds for every subset of a valid joint set, so any valid state is reachable by connects.
    """
    start = AssemblyState.empty(model)
    seen = {start.canonical_key()}
    queue: deque[tuple[AssemblyState, int]] = deque([(start, 0)])
    yielded = 0
    while queue:
        state, depth = queue.popleft()
        yield state
        yielded += 1
        if max_states is not None and yielded >= max_states:
            return
        if max_actions is not None and depth >= max_actions:
            continue
        for _, successor in feasible_connections(state):
            key = successor.canonical_key()
            if key not in seen:
                seen.add(key)
                queue.append((successor, depth + 1))
