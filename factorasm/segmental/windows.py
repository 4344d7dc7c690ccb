"""Window reductions of the semi-Markov recursion: the segment openings a segment may end on.

For frame ``t`` and state ``s`` the recursion needs

    W[b, t, s] = (+)_{d = 1..D_s} opened[b, t - d + 1, s] (x) dur[d - 1, s]

over a batch of B sequences, where ``opened[b, i, s]`` is the score of paths that open a
segment of ``s`` at frame ``i``. Two implementations share the interface ``push(t)``, ``cut(mask)``, ``reduce(t)``:

* :class:`DirectWindows`: any duration table, O(D * S) a step.
* :class:`BlockedWindows`: no duration term (uniform up to ``D_s``), O(S) a step by the van Herk
  / Gil-Werman block decomposition (van Herk, Pattern Recognit. Lett. 13(7), 1992): a window of
  length D is the suffix of one block of D frames plus the prefix of the next. It needs only an
  associative ``plus``, so it serves the log semiring as well as the max one.

Both read the caller's ``opened`` table, (B, T, S), which the caller fills row by row and cuts
(sets to ``-inf``) where a frame is impossible; ``cut`` tells a window to drop the same openings
from any partial reductions it keeps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from factorasm.segmental.semiring import Array, Semiring

MAX_BLOCK_GROUPS = 8
"""Above this many distinct duration bounds, :class:`DirectWindows` is used instead."""


class DirectWindows:
    """``W[:, t] = (+)_d opened[:, t-d+1] (x) dur[d-1]`` read straight off the table."""

    def __init__(self, semiring: Semiring, opened: Array, duration: Array) -> None:
        self.semiring, self.opened, self.duration = semiring, opened, duration
        self.longest = duration.shape[0]

    def push(self, t: int) -> None:
        """Nothing to keep: :meth:`reduce` reads the table."""

    def cut(self, mask: NDArray[np.bool_]) -> None:
        """Nothing to do: the caller cut ``opened`` itself."""

    def reduce(self, t: int) -> Array:
        """(B, S) window reduction ending at frame ``t``."""
        first = max(0, t - self.longest + 1)
        window = self.opened[:, t::-1][:, : t - first + 1] + self.duration[None, : t - first + 1]
        return self.semiring.sum(window, axis=1)


class _Group:
    """States sharing one bound ``D``: their running prefix and the previous block's suffixes."""

    def __init__(self, bound: int, columns: slice | NDArray[np.intp]) -> None:
        self.bound, self.columns = bound, columns
        self.prefix: Array | None = None  # (B, g): reduction of the current block up to t
        self.suffix: Array | None = None  # (B, D, g): row r reduces rows r..D-1 of the previous block


class BlockedWindows:
    """The same reduction with uniform durations, O(S) a step (see the module docstring)."""

    def __init__(self, semiring: Semiring, opened: Array, bounds: NDArray[np.intp]) -> None:
        self.semiring, self.opened = semiring, opened
        distinct = np.unique(bounds)
        self.groups = [
            _Group(int(d), slice(None) if distinct.size == 1 else np.flatnonzero(bounds == d)) for d in distinct
        ]

    def cut(self, mask: NDArray[np.bool_]) -> None:
        """Openings up to now are no longer usable where the (B, S) ``mask`` is set."""
        for group in self.groups:
            columns = mask[:, group.columns]
            group.prefix[columns] = -np.inf
            if group.suffix is not None:
                group.suffix[np.broadcast_to(columns[:, None, :], group.suffix.shape)] = -np.inf

    def push(self, t: int) -> None:
        """Take row ``t`` of ``opened`` into the running reductions (before any cut at ``t``)."""
        plus = self.semiring.plus
        for group in self.groups:
            current = self.opened[:, t, group.columns]
            if t % group.bound:
                group.prefix = plus(group.prefix, current)
                continue
            if t and group.bound > 1:
                block = self.opened[:, t - group.bound:t, group.columns]
                group.suffix = self.semiring.accumulate(block[:, ::-1], axis=1)[:, ::-1].copy()
            group.prefix = current.copy()

    def reduce(self, t: int) -> Array:
        """(B, S) window reduction ending at frame ``t`` (after :meth:`push` and any cut)."""
        if len(self.groups) == 1 and self._whole_block(self.groups[0], t):
            return self.groups[0].prefix
        value = np.empty(self.opened[:, t].shape)
        for group in self.groups:
            if self._whole_block(group, t):
                value[:, group.columns] = group.prefix
            else:
                value[:, group.columns] = self.semiring.plus(group.suffix[:, t % group.bound + 1], group.prefix)
        return value

    @staticmethod
    def _whole_block(group: _Group, t: int) -> bool:
        """Whether the window ``[t-D+1, t]`` lies inside the current block (clipped at 0)."""
        return t < group.bound or t % group.bound == group.bound - 1
