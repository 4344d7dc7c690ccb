"""Assembly actions: differences of states (paper, Sec. III-B).

An action has a sign and a partial kinematic graph ``delta``::

    connect(s, delta)    = s | delta
    disconnect(s, delta) = s - delta

``state_b - state_a`` gives the action between any two states. When it both adds and removes
joints it is a *compound* action (kind ``"compound"``), e.g. a part moved from one contact to
another within one labelled interval; applying it removes first, then adds.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Literal

from factorasm.assembly.joints import Joint
from factorasm.assembly.model import AssemblyModel
from factorasm.assembly.validation import complete_joints, validate_joints
from factorasm.errors import JointNotFoundError

if TYPE_CHECKING:
    from factorasm.assembly.state import AssemblyState

ActionKind = Literal["connect", "disconnect", "compound", "none"]


class Action:
    """A change of assembly state: joints ``removed`` then joints ``added``.

    Immutable and hashable (labelled equality). Build with :meth:`connect`, :meth:`disconnect`
    or as ``state_b - state_a``.
    """

    __slots__ = ("added", "model", "removed")

    def __init__(
        self,
        model: AssemblyModel,
        added: Iterable[Joint] = (),
        removed: Iterable[Joint] = (),
    ) -> None:
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "added", frozenset(added))
        object.__setattr__(self, "removed", frozenset(removed))

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("Action is immutable")

    @classmethod
    def connect(cls, model: AssemblyModel, joints: Iterable[Joint]) -> Action:
        """``connect(delta)``: ``joints`` (validated, plus the contacts they engage)."""
        return cls(model, added=complete_joints(model, joints))

    @classmethod
    def disconnect(cls, model: AssemblyModel, joints: Iterable[Joint]) -> Action:
        """``disconnect(delta)``: ``joints`` (validated, plus the contacts they engage)."""
        return cls(model, removed=complete_joints(model, joints))

    @property
    def kind(self) -> ActionKind:
        """``connect``, ``disconnect``, ``compound`` (both) or ``none`` (the identity)."""
        if self.added and self.removed:
            return "compound"
        if self.added:
            return "connect"
        return "disconnect" if self.removed else "none"

    @property
    def edges(self) -> tuple[tuple[str, str], ...]:
        """Sorted distinct part pairs the action touches."""
        return tuple(sorted({j.parts for j in self.added | self.removed}))

    def inverse(self) -> Action:
        """The action that undoes this one."""
        return Action(self.model, added=self.removed, removed=self.added)

    def apply(self, state: AssemblyState) -> AssemblyState:
        """The state after the action.

        Raises ``JointNotFoundError`` if a removed joint is not in ``state``,
        ``ContactOccupiedError`` if an added joint's contact is taken, and
        ``InconsistentGeometryError`` if an added joint closes a cycle that disagrees.
        """
        if state.model.fingerprint != self.model.fingerprint:
            raise ValueError(f"action of model '{self.model.name}' applied to '{state.model.name}'")
        missing = sorted(self.removed - state.joints)
        if missing:
            raise JointNotFoundError(
                f"cannot disconnect {missing[0]}: {state} has no such joint"
                + (f" (nor {len(missing) - 1} more)" if len(missing) > 1 else "")
            )
        kept = state.joints - self.removed
        validate_joints(self.model, kept, self.added)
        return state.with_joints(kept | self.added)

    def __call__(self, state: AssemblyState) -> AssemblyState:
        return self.apply(state)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Action):
            return NotImplemented
        return (
            self.added == other.added
            and self.removed == other.removed
            and self.model.fingerprint == other.model.fingerprint
        )

    def __hash__(self) -> int:
        return hash((self.added, self.removed))

    def __reduce__(self) -> tuple[object, ...]:
        return (Action, (self.model, self.added, self.removed))

    def __repr__(self) -> str:
        parts = []
        if self.removed:
            parts.append("disconnect(" + ", ".join(str(j) for j in sorted(self.removed)) + ")")
        if self.added:
            parts.append("connect(" + ", ".join(str(j) for j in sorted(self.added)) + ")")
        return " + ".join(parts) or "Action(none)"
