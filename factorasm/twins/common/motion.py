"""Continuous rigid motion of groups of parts: what the twins' hands do to the parts.

A :class:`Choreography` is a list of :class:`RigidMotion` s, each moving a group of parts by
a world-frame rigid transform ``G`` over ``[t0, t1]`` along a minimum-jerk profile (Flash and
Hogan, "The coordination of arm movements", J. Neurosci. 1985):

    s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5,       tau = (t - t0) / (t1 - t0)
    G(s)   = Tr(c + s (G c - c)) Rot(s log R_G) Tr(-c),  c the group's pivot

so the group turns about its pivot while the pivot travels along a straight line (not the
helix of a screw motion ``Exp(s log G)``, whose path is longer and faster), the speed
is zero at both ends, and the peak linear speed is ``1.875 |dx| / (t1 - t0)``. Motions of one
part never overlap in time; poses at any time are the composition of the motions so far, so
nothing teleports: every pose is a continuous function of time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from factorasm.geometry.lie import se3_exp, so3_exp, so3_log

Array = NDArray[np.float64]
MIN_JERK_PEAK = 1.875
"""Peak speed of the minimum-jerk profile, in units of mean speed."""


def yaw_pose(angle: float) -> Array:
    """(4, 4) turn by ``angle`` radians about the vertical z axis, as the exponential map gives it:
    ``se3_exp([0, 0, angle, 0, 0, 0])``. The twins' files are made with it; the same rotation by
    Rodrigues' formula (:func:`factorasm.geometry.se3.rot_z`) differs from it in the last bits."""
    return se3_exp([0.0, 0.0, angle, 0.0, 0.0, 0.0])


def min_jerk(tau: Array) -> Array:
    """The minimum-jerk profile on [0, 1] (clamped outside), shape as ``tau``."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


@dataclass(frozen=True)
class RigidMotion:
    """Move the parts ``group`` (indices) by the world transform ``transform`` (4, 4) over
    ``[start, end]``, turning about ``pivot`` (3,)."""

    group: tuple[int, ...]
    start: float
    end: float
    transform: Array
    pivot: Array

    def at(self, times: Array) -> Array:
        """(T, 4, 4) the partial transform ``G(s(t))`` at each time (identity before, ``G`` after)."""
        share = min_jerk((times - self.start) / max(self.end - self.start, 1e-9))
        shift = self.transform[:3, :3] @ self.pivot + self.transform[:3, 3] - self.pivot
        turn = so3_log(self.transform[:3, :3])
        out = np.tile(np.eye(4), (len(times), 1, 1))
        out[:, :3, :3] = so3_exp(share[:, None] * turn)
        out[:, :3, 3] = self.pivot + share[:, None] * shift - out[:, :3, :3] @ self.pivot
        return out


@dataclass
class Choreography:
    """The motions of one recording, applied in order to the parts' initial poses (N, 4, 4).

    ``current`` follows the poses after every motion added so far, so a planner can place the
    next motion relative to where things are.
    """

    initial: Array
    motions: list[RigidMotion] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.current = self.initial.copy()
        self._busy_until = np.full(len(self.initial), -np.inf)

    def move(self, group: tuple[int, ...], start: float, end: float, transform: Array,
             pivot: Array | None = None) -> None:
        """Move ``group`` by ``transform`` (world frame) over ``[start, end]``; the pivot
        defaults to the mean position of the group's parts."""
        if end <= start:
            raise ValueError(f"a motion must take time: [{start}, {end}]")
        if (self._busy_until[list(group)] > start + 1e-9).any():
            raise ValueError(f"parts {group} are still moving at {start}")
        pivot = self.current[list(group), :3, 3].mean(axis=0) if pivot is None else pivot
        self.motions.append(RigidMotion(tuple(group), start, end, np.asarray(transform, dtype=np.float64), pivot))
        self.current[list(group)] = transform @ self.current[list(group)]
        self._busy_until[list(group)] = end

    def move_to(self, group: tuple[int, ...], start: float, end: float, part: int, target: Array) -> None:
        """Move ``group`` rigidly so that ``part`` (one of it) ends at ``target`` (4, 4)."""
        self.move(group, start, end, target @ np.linalg.inv(self.current[part]))

    def travel_time(self, group: tuple[int, ...], transform: Array, max_speed: float, minimum: float) -> float:
        """Seconds a minimum-jerk motion of ``group`` by ``transform`` needs so that no part
        origin exceeds ``max_speed`` (m/s), at least ``minimum``. A point at distance ``r``
        from the pivot moves at ``s'(t) |d + theta axis x R(s theta) (p - c)| <= s'(t) (|d| +
        theta r)`` for the pivot's shift ``d`` and the turn ``theta``; ``s'`` peaks at 1.875 / T."""
        points = self.current[list(group), :3, 3]
        pivot = points.mean(axis=0)
        shift = np.linalg.norm(transform[:3, :3] @ pivot + transform[:3, 3] - pivot)
        turn = np.linalg.norm(so3_log(transform[:3, :3]))
        reach = float(shift + turn * np.linalg.norm(points - pivot, axis=1).max())
        return max(minimum, MIN_JERK_PEAK * reach / max_speed)

    def poses(self, times: Array) -> Array:
        """(T, N, 4, 4) the parts' poses at ``times``.

        Per part, its motions in time order have prefix products ``P_j = G_j ... G_1 P_0``
        (``P_0`` the initial pose); at a time after ``j`` of them ended the pose is ``P_j``,
        or ``G_{j+1}(s(t)) P_j`` inside motion ``j + 1``. So each motion's partial transform is
        evaluated only at the times inside it: O(T N + sum of motion windows)."""
        times = np.asarray(times, dtype=np.float64)
        poses = np.broadcast_to(self.initial, (len(times), *self.initial.shape)).copy()
        for part in range(len(self.initial)):
            motions = [m for m in self.motions if part in m.group]  # in the order added: time order
            if not motions:
                continue
            prefix = [self.initial[part]]
            for motion in motions:  # G(s(end)), not G itself: bit-identical to composing every motion at every time
                prefix.append(motion.at(np.array([motion.end]))[0] @ prefix[-1])
            ended = np.searchsorted(np.array([m.end for m in motions]), times, side="right")
            poses[:, part] = np.stack(prefix)[ended]
            for j, motion in enumerate(motions):
                inside = np.flatnonzero((ended == j) & (times > motion.start) & (times < motion.end))
                if inside.size:
                    poses[inside, part] = motion.at(times[inside]) @ prefix[j]
        return poses


def ornstein_uhlenbeck(num: int, dt: float, sigma: Array, time_constant_s: float, rng: np.random.Generator) -> Array:
    """(num, d) a stationary Ornstein-Uhlenbeck path with per-coordinate std ``sigma`` (d,)
    and correlation ``exp(-dt / time_constant_s)`` between consecutive samples: a smooth,
    bounded wander (a head's sway), unlike a random walk, which drifts without bound."""
    sigma = np.asarray(sigma, dtype=np.float64)
    rho = np.exp(-dt / time_constant_s)
    path = np.empty((num, len(sigma)))
    path[0] = rng.normal(size=len(sigma)) * sigma
    innovations = rng.normal(size=(num, len(sigma))) * sigma * np.sqrt(1.0 - rho**2)
    for k in range(1, num):
        path[k] = rho * path[k - 1] + innovations[k]
    return path
