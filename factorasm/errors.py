"""One exception hierarchy for the whole library.

Every error names its culprit (a file and line, a model key, a part or contact) and, where a
finite set of choices exists, the valid ones. Catch :class:`FactorasmError` to catch them all.
"""

from __future__ import annotations

from collections.abc import Iterable


def _choices(values: Iterable[object]) -> str:
    """Format a list of valid choices for an error message."""
    return ", ".join(sorted(str(v) for v in values)) or "(none)"


class FactorasmError(Exception):
    """Base class of every error this library raises on purpose. An error built from other
    arguments than its message keeps them in ``_arguments``, so that it pickles (it crosses
    from a worker process to the caller intact)."""

    def __reduce__(self) -> tuple[object, tuple[object, ...], dict[str, object]]:
        return type(self), getattr(self, "_arguments", self.args), self.__dict__


class ModelFileError(FactorasmError, ValueError):
    """A model file is malformed; the message names the file and the offending key."""

    def __init__(self, path: object, key: str, problem: str) -> None:
        self.path, self.key, self.problem = path, key, problem
        self._arguments = (path, key, problem)
        super().__init__(f"{path}: key '{key}': {problem}")


class FileFormatError(FactorasmError, ValueError):
    """A data file is malformed; the message names the file, the line (where there is one) and
    the field or key."""

    def __init__(self, path: object, line: int, field: str, problem: str) -> None:
        self.path, self.line, self.field, self.problem = path, line, field, problem
        self._arguments = (path, line, field, problem)
        where = f", line {line}" if line else ""
        super().__init__(f"{path}{where}, field '{field}': {problem}")


class LabelFormatError(FileFormatError):
    """A label file row is malformed."""


class DatasetFormatError(FileFormatError):
    """A dataset manifest or stream table is malformed (see the README's dataset format)."""


class AssemblyError(FactorasmError, ValueError):
    """An operation on assembly states or actions is impossible."""


class UnknownPartError(AssemblyError, KeyError):
    """A part name that the model does not define."""

    def __init__(self, part: str, model: str, valid: Iterable[str]) -> None:
        valid = tuple(valid)
        self.part, self._arguments = part, (part, model, tuple(valid))
        super().__init__(f"unknown part '{part}' in model '{model}'; valid parts: {_choices(valid)}")

    __str__ = Exception.__str__


class UnknownContactError(AssemblyError, KeyError):
    """A contact point name that the part's type does not define."""

    def __init__(self, part: str, contact: str, valid: Iterable[str]) -> None:
        valid = tuple(valid)
        self.part, self.contact, self._arguments = part, contact, (part, contact, valid)
        super().__init__(
            f"part '{part}' has no contact point '{contact}'; valid contacts: {_choices(valid)}"
        )

    __str__ = Exception.__str__


class IncompatibleContactsError(AssemblyError):
    """Two contact points whose kinds the model does not allow to mate, or a bad twist."""


class ContactOccupiedError(AssemblyError):
    """A connect action would attach a second joint to a contact point that already has one."""


class JointNotFoundError(AssemblyError):
    """A disconnect action names a joint that the state does not contain."""


class InconsistentGeometryError(AssemblyError):
    """The joints of a cycle (or two joints between the same parts) disagree on a relative pose."""


class NotConnectedError(AssemblyError):
    """A relative pose was asked of two parts that lie in different connected components."""


class OutOfVocabularyError(FactorasmError, KeyError):
    """A state that a closed vocabulary does not contain."""

    __str__ = Exception.__str__


class SegmentalInputError(FactorasmError, ValueError):
    """Bad input to the semi-Markov layer: NaN scores, shapes, duration bounds, dead paths."""


class PoseInputError(FactorasmError, ValueError):
    """Bad pose input: shapes, NaN poses, rotations that are not rotations, unknown parts."""


class FactorConfigError(FactorasmError, ValueError):
    """An unknown factor, or a factor parameter that is unknown, missing or out of range
    (``parameter`` names it, where there is one)."""

    def __init__(self, problem: str, parameter: str | None = None) -> None:
        self.parameter, self._arguments = parameter, (problem, parameter)
        super().__init__(problem)


class RotationProjectedWarning(UserWarning):
    """Nearly-orthonormal rotations were replaced by the closest rotations (see PoseObservations)."""
