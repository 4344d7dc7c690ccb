"""Joints: the edges of a kinematic constraint graph (paper, Sec. III-A)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, order=True)
class Joint:
    """Contact ``contact_a`` of ``part_a`` meets contact ``contact_b`` of ``part_b``.

    ``twist_deg`` is the discrete rotation about the contact axis (0 for most joints; DUPLO
    studs allow 0/90/180/270). A joint is unordered: the constructor sorts its two ends so that
    ``Joint(a, ca, b, cb) == Joint(b, cb, a, ca)`` (the twist is the same read from either end,
    because ``F Rz(-theta) = Rz(theta) F``).
    """

    part_a: str
    contact_a: str
    part_b: str
    contact_b: str
    twist_deg: int = 0

    def __post_init__(self) -> None:
        if (self.part_b, self.contact_b) < (self.part_a, self.contact_a):
            a, ca = self.part_a, self.contact_a
            object.__setattr__(self, "part_a", self.part_b)
            object.__setattr__(self, "contact_a", self.contact_b)
            object.__setattr__(self, "part_b", a)
            object.__setattr__(self, "contact_b", ca)
        twist = self.twist_deg
        if isinstance(twist, bool) or not float(twist).is_integer():
            raise ValueError(f"joint twist must be a whole number of degrees, got {twist!r}")
        object.__setattr__(self, "twist_deg", int(twist) % 360)

    @property
    def parts(self) -> tuple[str, str]:
        """The two parts, in the joint's sorted order."""
        return (self.part_a, self.part_b)

    @property
    def ends(self) -> tuple[tuple[str, str], tuple[str, str]]:
        """The two (part, contact) ends."""
        return ((self.part_a, self.contact_a), (self.part_b, self.contact_b))

    def contact_on(self, part: str) -> str:
        """The joint's contact on ``part`` (``ValueError`` if the joint does not touch it)."""
        if part == self.part_a:
            return self.contact_a
        if part == self.part_b:
            return self.contact_b
        raise ValueError(f"joint {self} does not touch part '{part}'")

    def other(self, part: str) -> str:
        """The part at the other end from ``part``."""
        return self.part_b if part == self.part_a else self.part_a

    def __str__(self) -> str:
        twist = f"@{self.twist_deg}" if self.twist_deg else ""
        return f"{self.part_a}.{self.contact_a}-{self.part_b}.{self.contact_b}{twist}"
