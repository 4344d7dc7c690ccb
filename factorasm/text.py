"""Counts with their nouns, for every message and summary line of the runners and the CLI."""

from __future__ import annotations

_SIBILANT_ENDINGS = ("s", "x", "z", "ch", "sh")


def counted(count: int, noun: str, plural: str | None = None) -> str:
    """``count`` and ``noun``, the noun's last word in the plural unless ``count`` is 1:
    ``counted(1, "unlabelled video")`` is ``"1 unlabelled video"``, ``counted(2, "class")``
    ``"2 classes"``. ``plural`` replaces the regular plural of the whole noun ("2 children")."""
    if count == 1:
        return f"{count} {noun}"
    if plural is None:
        head, _, last = noun.rpartition(" ")
        last += "es" if last.endswith(_SIBILANT_ENDINGS) else "s"
        plural = f"{head} {last}" if head else last
    return f"{count} {plural}"
