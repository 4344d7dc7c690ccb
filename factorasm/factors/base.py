"""Observation factors and their registry.

A factor turns observations and hypothesised states into a (T, S) float64 array of per-frame
log-scores (``-inf`` for impossible), the input of the semi-Markov layer. Factors are
dataclasses whose fields are their parameters; a model file names them in ``[factors.NAME]``
tables, and a user registers a new one with :func:`register_factor`.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.data.format.observations import PoseObservations
from factorasm.errors import FactorConfigError, ModelFileError
from factorasm.factors.terms import LinearTerms

FACTORS: dict[str, type[Factor]] = {}
"""Registered factor classes by name."""


class Factor(ABC):
    """Per-frame log-scores of hypothesised assembly states (subclass as a dataclass)."""

    name: ClassVar[str]

    @abstractmethod
    def score(self, observations: PoseObservations, states: Sequence[AssemblyState]) -> NDArray[np.float64]:
        """(T, S) log-scores of ``states`` (one model) for T frames of ``observations``."""

    def parameters(self) -> dict[str, Any]:
        """The factor's parameters, as a model file writes them."""
        return dataclasses.asdict(self)

    # Fitting (see factorasm.factors.terms): a factor whose score is linear in some parameters
    # per symmetric variant names them in ``linear`` and returns the terms.
    linear: ClassVar[tuple[str, ...]] = ()
    """Names of the parameters the score is linear in, as :meth:`linear_values` gives them."""
    linear_positive: ClassVar[tuple[str, ...]] = ()
    """Those of them that must stay > 0."""

    def linear_terms(self, observations: PoseObservations, states: Sequence[AssemblyState]) -> LinearTerms:
        """Offset and terms with ``score = combine_k(offset + sum_j theta_j term_j)``. By default
        the score itself, with no terms: a factor that declares no ``linear`` parameters is used
        as it is, never fitted."""
        scores = self.score(observations, states)
        return LinearTerms.stack([(scores[:, s][None], {}) for s in range(scores.shape[1])], "max")

    def linear_values(self) -> dict[str, float]:
        """The current values of the ``linear`` parameters."""
        return {name: float(getattr(self, name)) for name in self.linear}

    def with_linear_values(self, values: Mapping[str, float]) -> Factor:
        """A copy with the ``linear`` parameters set to ``values``."""
        return dataclasses.replace(self, **{name: float(values[name]) for name in self.linear})


def register_factor(cls: type[Factor]) -> type[Factor]:
    """Class decorator: make a :class:`Factor` dataclass available by its ``name``. Registering
    the same definition again (the same module and class name: a notebook cell run twice, a
    module reloaded) replaces the earlier class; another class under a taken name is refused."""
    if not (isinstance(cls, type) and issubclass(cls, Factor) and dataclasses.is_dataclass(cls)):
        raise TypeError(f"{cls!r} must be a dataclass subclassing factorasm.factors.Factor")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{cls.__name__} needs a class attribute `name`")
    earlier = FACTORS.get(name)
    if earlier is not None and (earlier.__module__, earlier.__qualname__) != (cls.__module__, cls.__qualname__):
        raise FactorConfigError(f"a factor named {name!r} is already registered "
                                f"({earlier.__module__}.{earlier.__qualname__}); choose another name")
    FACTORS[name] = cls
    return cls


def make_factor(name: str, parameters: Mapping[str, Any] | None = None) -> Factor:
    """An instance of the factor registered as ``name`` with ``parameters`` (the rest default).
    Installed packages' factors (the ``factorasm.factors`` entry-point group) are loaded the
    first time a name is not found."""
    if name not in FACTORS:
        from factorasm.factors.plugins import load_entry_points

        load_entry_points()
    if name not in FACTORS:
        raise FactorConfigError(f"unknown factor {name!r}; registered: {', '.join(sorted(FACTORS)) or 'none'} "
                                f"(a factor of your own: pass --plugin FILE.py or --plugin MODULE, or install it "
                                f"under the 'factorasm.factors' entry-point group)")
    cls = FACTORS[name]
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    given = dict(parameters or {})
    unknown = sorted(set(given) - set(fields))
    if unknown:
        raise FactorConfigError(f"factor {name!r} has no parameter {unknown[0]!r}; parameters: {', '.join(fields)}",
                                unknown[0])
    return cls(**given)


def factors_from_model(model: AssemblyModel) -> dict[str, Factor]:
    """The factors a model file declares in ``[factors.NAME]`` tables; any problem is a
    :class:`ModelFileError` naming the file and the dotted key."""
    factors = {}
    for name, parameters in model.factor_specs.items():
        try:
            factors[name] = make_factor(name, parameters)
        except FactorConfigError as error:
            key = f"factors.{name}" + (f".{error.parameter}" if error.parameter else "")
            raise ModelFileError(model.source or "<model>", key, str(error)) from None
    return factors


def check_choice(value: object, field: str, choices: Sequence[object]) -> None:
    """Raise :class:`FactorConfigError` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise FactorConfigError(f"{field} must be one of {', '.join(map(repr, choices))}, got {value!r}", field)


def check_positive(value: object, field: str) -> float:
    """``value`` as a float, or :class:`FactorConfigError` unless it is finite and > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise FactorConfigError(f"{field} must be a finite number > 0, got {value!r}", field)
    return float(value)


def same_model(states: Sequence[AssemblyState]) -> AssemblyModel:
    """The one model of ``states`` (an error if they mix models or there are none)."""
    if not states:
        raise FactorConfigError("no states to score")
    model = states[0].model
    for k, state in enumerate(states):
        if state.model.fingerprint != model.fingerprint:
            raise FactorConfigError(f"state {k} belongs to model '{state.model.name}', not '{model.name}'")
    return model
