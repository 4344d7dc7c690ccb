"""A twin's knobs: a frozen dataclass of numbers, validated on construction and settable from text.

Each twin's configuration (:class:`~factorasm.twins.chair.config.TwinConfig`,
:class:`~factorasm.twins.blocks.config.BlocksTwinConfig`) is a frozen dataclass deriving from
:class:`Knobs`, whose class attributes say which knobs are probabilities, which must be
positive and which whole; :func:`check_knobs` enforces them, :func:`knobs_from_text` reads
knobs from command-line text, and :func:`config_dict` gives the plain dict that manifests,
caches and reports record.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any, ClassVar, Self, TypeVar

import numpy as np

Config = TypeVar("Config")


class Knobs:
    """Base of a twin's frozen dataclass of knobs: ``PROBABILITIES`` lie in [0, 1) ([0, 1] for
    those also in ``CLOSED``), ``POSITIVE`` ones are > 0, ``WHOLE`` ones whole numbers >= 1, every
    knob a finite number >= 0 (:func:`check_knobs`, run on construction). Not a dataclass
    itself: its class attributes are no knobs."""

    PROBABILITIES: ClassVar[tuple[str, ...]] = ()
    POSITIVE: ClassVar[tuple[str, ...]] = ()
    CLOSED: ClassVar[tuple[str, ...]] = ()
    WHOLE: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        check_knobs(self, self.PROBABILITIES, self.POSITIVE, closed=self.CLOSED, whole=self.WHOLE)

    @classmethod
    def with_knobs(cls, knobs: dict[str, str]) -> Self:
        """The defaults with some knobs set from text (``{"dropout": "0.3"}``)."""
        return knobs_from_text(cls, knobs)


def check_knobs(config: object, probabilities: tuple[str, ...], positive: tuple[str, ...],
                closed: tuple[str, ...] = (), whole: tuple[str, ...] = ()) -> None:
    """Validate a twin's knobs: every one a finite number >= 0; ``probabilities`` in [0, 1)
    ([0, 1] for those also in ``closed``); ``positive`` > 0; ``whole`` whole numbers >= 1.
    ``ValueError`` names the knob."""
    for name, value in asdict(config).items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ValueError(f"twin knob {name} must be a finite number, got {value!r}")
        shut = name in closed
        if name in probabilities and not (0.0 <= value <= 1.0 if shut else 0.0 <= value < 1.0):
            raise ValueError(f"twin knob {name} must be in [0, 1{']' if shut else ')'}, got {value}")
        if name in positive and value <= 0:
            raise ValueError(f"twin knob {name} must be > 0, got {value}")
        if value < 0:
            raise ValueError(f"twin knob {name} must be >= 0, got {value}")
        if name in whole and (int(value) != value or value < 1):
            raise ValueError(f"twin knob {name} must be a whole number >= 1, got {value}")


def knobs_from_text(cls: type[Config], knobs: dict[str, str]) -> Config:
    """``cls()``'s defaults with some knobs set from text (``{"dropout": "0.3"}``)."""
    fields = asdict(cls())
    unknown = sorted(set(knobs) - set(fields))
    if unknown:
        raise ValueError(f"unknown twin knob {unknown[0]!r}; knobs: {', '.join(fields)}")
    values = {}
    for name, text in knobs.items():
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"twin knob {name} must be a number, got {text!r}") from None
        if isinstance(fields[name], int) and value != round(value):
            raise ValueError(f"twin knob {name} must be a whole number, got {text!r}")
        values[name] = type(fields[name])(value)
    return cls(**values)


def config_dict(config: Any) -> dict[str, float]:
    """The knobs as a plain dict (for manifests and reports)."""
    return asdict(config)
