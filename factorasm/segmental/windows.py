"""Window reductions of the semi-Markov recursion: the segment openings a segment may end on.

For frame ``t`` and state ``s`` the recursion needs

    W[b, t, s] = (+)_{d = 1..D_s} opened[b, t - d + 1, s] (x) dur[d - 1, s]

over a batch of B sequences, where ``opened[b, i, s]`` is the score of paths that open a
segment of ``s`` at frame ``i`` (Sarawagi & Cohen, NIPS 2004, with the transition sum factored
out of the duration sum). Three implementations share the interface ``push(t)``,
``cut(mask)``, ``reduce(t)``:

* :class:`BlockedWindows`: no duration term (uniform up to ``D_s``), O(S) a step by the van Herk
  / Gil-Werman block decomposition (van Herk, Pattern Recognit. Lett. 13(7), 1992): a window of
  length D is the suffix of one block of D frames plus the prefix of the next. It needs only an
  associative ``plus``, so it serves the log semiring as well as the max one.
* :class:`MaxTableWindows`: any (D, S) duration table in the max semiring, O(D * S) a step, one
  compiled (numba) pass over the last D rows of the table: ``max_d opened[t-d+1] + dur[d-1]``.
* :class:`LogTableWindows`: any (D, S) duration table in the log semiring, O(D * S) a step with
  no exponential per window element. Each state ``s`` keeps the openings of its window in
  exponential space relative to a reference ``r[s]``, in a ring of the last D frames:
  ``u[i, s] = exp(opened[i, s] - r[s])``; the table is kept as ``v[d, s] = exp(dur[d, s] - p[s])``
  with ``p[s]`` its finite maximum, so

      W[t, s] = r[s] + p[s] + log(sum_d u[t-d+1, s] * v[d-1, s])

  is one multiply-accumulate over the window and one logarithm per state. An opening more than
  ``MARGIN`` (:data:`~factorasm.segmental.kernels.MARGIN`, 300) nats above ``r[s]`` becomes the
  new reference (the ring column is multiplied by ``exp(r_old - r_new)``), so every stored value
  is at most ``exp(MARGIN)`` and no sum can overflow. A sum below :data:`~factorasm.segmental.kernels.TINY` while a finite opening is
  still in the window may have lost terms to underflow: that cell is recomputed exactly by
  log-sum-exp over its window, and where every opening there has fallen more than ``MARGIN``
  below ``r[s]``, the reference moves down to their maximum (the column is recomputed). Error:
  a term lost to underflow is below 2.3e-308 relative to ``exp(r + p)``, so for a sum ``>= TINY``
  the relative error from underflow is under ``D * 2.3e-28``; each stored value carries the
  rounding of one exponential and of at most ``D`` rebasing products (one per frame it stays),
  each term that of one product with ``v``, and the sum that of ``D`` additions, so
  ``|W - W_exact| <= (3 D + 3) * eps`` (``eps = 2.2e-16``; 2e-13 for D = 300) plus that
  underflow term.

All three read the caller's ``opened`` table, (B, T, S), which the caller fills row by row and
cuts (sets to ``-inf``) where a frame is impossible; ``cut`` tells a window to drop the same
openings from any partial reductions it keeps. The compiled loops are in
:mod:`~factorasm.segmental.kernels`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from factorasm.segmental import kernels
from factorasm.segmental.semiring import Array, LogSemiring, MaxSemiring, Semiring

MAX_BLOCK_GROUPS = 8
"""Above this many distinct duration bounds, the table windows are used instead."""


def table_windows(semiring: Semiring, opened: Array, duration: Array,
                  bounds: NDArray[np.intp]) -> MaxTableWindows | LogTableWindows:
    """The compiled windows for a (D, S) ``duration`` table (``-inf`` beyond each bound ``D_s``)."""
    kinds = {MaxSemiring.name: MaxTableWindows, LogSemiring.name: LogTableWindows}
    if semiring.name not in kinds:
        raise TypeError(f"no duration-table windows for the {semiring.name!r} semiring")
    return kinds[semiring.name](opened, duration, bounds)


class MaxTableWindows:
    """``W[:, t] = max_d opened[:, t-d+1] + dur[d-1]`` read straight off the table (compiled;
    the table's ``-inf`` cells beyond each ``D_s`` bound the windows, so ``bounds`` is not read)."""

    def __init__(self, opened: Array, duration: Array, bounds: NDArray[np.intp]) -> None:
        self.opened, self.duration = opened, np.ascontiguousarray(duration)
        self.value = np.empty((opened.shape[0], opened.shape[2]))

    def push(self, t: int) -> None:
        """Nothing to keep: :meth:`reduce` reads the table."""

    def cut(self, mask: NDArray[np.bool_]) -> None:
        """Nothing to do: the caller cut ``opened`` itself."""

    def reduce(self, t: int) -> Array:
        """(B, S) window reduction ending at frame ``t`` (a buffer reused by the next call)."""
        kernels.max_window(self.opened, t, self.duration, self.value)
        return self.value


class LogTableWindows:
    """The same reduction in the log semiring, in scaled exponential space (module docstring)."""

    def __init__(self, opened: Array, duration: Array, bounds: NDArray[np.intp]) -> None:
        size, _, num_states = opened.shape
        longest = duration.shape[0]
        self.opened, self.duration = opened, np.ascontiguousarray(duration)
        self.bounds = np.ascontiguousarray(bounds, dtype=np.int64)
        peak = np.max(self.duration, axis=0)
        self.peak = np.where(np.isfinite(peak), peak, 0.0)
        self.exp_duration = np.exp(self.duration - self.peak)
        self.ring = np.zeros((size, longest, num_states))  # row i mod D: u of frame i (the last D frames)
        self.reference = np.full((size, num_states), -np.inf)
        self.live = np.zeros((size, num_states), dtype=np.int64)  # finite openings in each window
        self.no_cut = np.zeros((size, num_states), dtype=np.bool_)
        self.mask = self.no_cut
        self.value = np.empty((size, num_states))

    def push(self, t: int) -> None:
        """Nothing to do yet: :meth:`reduce` takes row ``t`` in, after any cut."""

    def cut(self, mask: NDArray[np.bool_]) -> None:
        """Openings up to now are no longer usable where the (B, S) ``mask`` is set (applied by
        the next :meth:`reduce`)."""
        self.mask = np.ascontiguousarray(mask)

    def reduce(self, t: int) -> Array:
        """(B, S) window reduction ending at frame ``t`` (a buffer reused by the next call)."""
        kernels.log_window(self.opened, t, self.duration, self.exp_duration, self.peak, self.bounds, self.ring,
                           self.reference, self.live, self.mask, self.value)
        self.mask = self.no_cut
        return self.value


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
