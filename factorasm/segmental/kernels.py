"""Compiled inner loops (numba) of the semi-Markov recursion: one call per frame each.

The recursion's loop over frames stays in Python (:meth:`SemiMarkovCRF.forward`); what one
frame costs is here, compiled, so that a step is a few calls instead of dozens of numpy
operations on (B, S) rows:

* the transition products of :mod:`~factorasm.segmental.semiring`: max-plus over a dense (S, S)
  matrix or over the incoming edges of each state (CSR by destination: the edges into ``s``
  are ``ptr[s]:ptr[s+1]``), the scaled exponential product over those edges, and the
  logarithm of a scaled product with its exact log-sum-exp fallback;
* the duration-table windows of :mod:`~factorasm.segmental.windows` (max and log semirings).

Shapes: B sequences, S states, E edges, D the longest duration. Every kernel takes float64
log values with ``-inf`` for impossible and never exponentiates an unshifted value. Kernels
are cached on disk (``cache=True``): the first call in a fresh environment compiles them.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Index = NDArray[np.intp]

TINY = 1e-280
"""Below this a sum in scaled exponential space may have lost terms to underflow (each lost
term is below 2.3e-308 of the scale): such cells are recomputed exactly in log space."""

MARGIN = 300.0
"""How far (nats) an opening may rise above its state's reference before it becomes the
reference in :func:`log_window` (``exp(MARGIN)`` bounds every stored value)."""


# ------------------------------------------------------------------ transition products
@numba.njit(cache=True)
def max_plus_dense(alpha: Array, weights: Array) -> Array:
    """(B, S) ``max_{s'} alpha[b, s'] + weights[s', s]`` for an (S, S) ``weights``."""
    size, num_states = alpha.shape
    beta = np.full((size, num_states), -np.inf)
    for b in range(size):
        best = beta[b]
        for source in range(num_states):
            if alpha[b, source] == -np.inf:
                continue
            row, value = weights[source], alpha[b, source]
            for s in range(num_states):
                best[s] = max(best[s], value + row[s])
    return beta


@numba.njit(cache=True, inline="always")
def _over_incoming(values: Array, ptr: Index, src: Index, edge: Array, max_plus: bool) -> Array:
    """(B, S) reduction over the edges into each state: ``max_{e into s} values[b, src[e]] +
    edge[e]`` (``-inf`` where nothing enters) when ``max_plus``, else ``sum_{e into s}
    values[b, src[e]] * edge[e]`` (0 where nothing enters). Inlined into each caller with a
    constant ``max_plus``, so the compiler drops the other branch from the inner loop."""
    size, num_states = values.shape
    result = np.empty((size, num_states))
    for b in range(size):
        row = values[b]
        for s in range(num_states):
            total = -np.inf if max_plus else 0.0
            for e in range(ptr[s], ptr[s + 1]):
                if max_plus:
                    total = max(total, row[src[e]] + edge[e])
                else:
                    total += row[src[e]] * edge[e]
            result[b, s] = total
    return result


@numba.njit(cache=True)
def max_plus_incoming(alpha: Array, ptr: Index, src: Index, weight: Array) -> Array:
    """(B, S) ``max_{e into s} alpha[b, src[e]] + weight[e]`` (``-inf`` where nothing enters)."""
    return _over_incoming(alpha, ptr, src, weight, True)


@numba.njit(cache=True)
def product_incoming(values: Array, ptr: Index, src: Index, factor: Array) -> Array:
    """(B, S) ``sum_{e into s} values[b, src[e]] * factor[e]``: a sparse (S, S) product."""
    return _over_incoming(values, ptr, src, factor, False)


@numba.njit(cache=True)
def shifted_exp(alpha: Array) -> tuple[Array, Array]:
    """``(exp(alpha - m), m)`` with ``m[b]`` the row maximum of ``alpha`` (0 for an all ``-inf`` row)."""
    size, num_states = alpha.shape
    peak = np.zeros(size)
    scaled = np.empty((size, num_states))
    for b in range(size):
        top = -np.inf
        for s in range(num_states):
            top = max(top, alpha[b, s])
        if top > -np.inf:
            peak[b] = top
        for s in range(num_states):
            scaled[b, s] = math.exp(alpha[b, s] - peak[b])
    return scaled, peak


@numba.njit(cache=True)
def log_of_product(product: Array, peak: Array, column_peak: Array, alpha: Array, ptr: Index, src: Index,
                   weight: Array) -> Array:
    """(B, S) ``peak[b] + column_peak[s] + log(product[b, s])`` where ``product >= TINY``; below
    it, the exact ``log sum_{e into s} exp(alpha[b, src[e]] + weight[e])`` (``-inf`` if none)."""
    size, num_states = product.shape
    beta = np.empty((size, num_states))
    for b in range(size):
        for s in range(num_states):
            if product[b, s] >= TINY:
                beta[b, s] = peak[b] + column_peak[s] + math.log(product[b, s])
                continue
            top = -np.inf
            for e in range(ptr[s], ptr[s + 1]):
                top = max(top, alpha[b, src[e]] + weight[e])
            if top == -np.inf:
                beta[b, s] = top
                continue
            total = 0.0
            for e in range(ptr[s], ptr[s + 1]):
                total += math.exp(alpha[b, src[e]] + weight[e] - top)
            beta[b, s] = top + math.log(total)
    return beta


# -------------------------------------------------------------------- duration windows
@numba.njit(cache=True)
def max_window(opened: Array, t: int, duration: Array, value: Array) -> None:
    """``value[b, s] = max_{d < min(D, t+1)} opened[b, t-d, s] + duration[d, s]`` for the
    (B, T, S) ``opened`` table and a (D, S) ``duration`` table."""
    size, _, num_states = opened.shape
    reach = min(duration.shape[0], t + 1)
    for b in range(size):
        best = value[b]
        best[:] = -np.inf
        for d in range(reach):
            row, weights = opened[b, t - d], duration[d]
            for s in range(num_states):
                best[s] = max(best[s], row[s] + weights[s])


@numba.njit(cache=True)
def log_window(opened: Array, t: int, duration: Array, exp_duration: Array, peak: Array, bounds: Index,
               ring: Array, reference: Array, live: Index, mask: NDArray[np.bool_], value: Array) -> None:
    """One frame of the scaled exponential window of :class:`~factorasm.segmental.windows.LogTableWindows`.

    ``opened`` (B, T, S) log openings (row ``t`` new, cut already); ``duration`` (D, S) log
    table, ``exp_duration = exp(duration - peak)``, ``peak`` (S,); ``bounds`` (S,) ``D_s``;
    state kept between frames: ``ring`` (B, D, S) (row ``i mod D``: ``exp(opened[i] -
    reference)``), ``reference`` (B, S), ``live`` (B, S) the finite openings in each window;
    ``mask`` (B, S) windows cut at this frame. Drops the cut windows and the opening that
    leaves each window, takes row ``t`` in (rebasing where it rises ``MARGIN`` above the
    reference), then ``value = reference + peak + log(sum_d ring * exp_duration)``, exact where
    that sum is below ``TINY``.
    """
    size, _, num_states = opened.shape
    longest = duration.shape[0]
    slot = t % longest
    reach = min(longest, t + 1)
    for b in range(size):
        for s in range(num_states):
            if mask[b, s]:
                live[b, s] = 0
                for r in range(longest):
                    ring[b, r, s] = 0.0
            elif t >= bounds[s] and opened[b, t - bounds[s], s] > -np.inf:
                live[b, s] -= 1  # the opening at t - D_s leaves the window
            opening = opened[b, t, s]
            if opening == -np.inf:
                ring[b, slot, s] = 0.0
                continue
            if live[b, s] == 0:  # every stored value in the window is 0: any reference will do
                reference[b, s] = opening
            elif opening > reference[b, s] + MARGIN:
                factor = math.exp(reference[b, s] - opening)
                for r in range(longest):
                    ring[b, r, s] *= factor
                reference[b, s] = opening
            live[b, s] += 1
            ring[b, slot, s] = math.exp(opening - reference[b, s])
        total = np.zeros(num_states)
        for d in range(reach):
            row, weights = ring[b, slot - d if d <= slot else slot - d + longest], exp_duration[d]
            for s in range(num_states):
                total[s] += row[s] * weights[s]
        for s in range(num_states):
            if total[s] >= TINY:
                value[b, s] = reference[b, s] + peak[s] + math.log(total[s])
            elif live[b, s] == 0:
                value[b, s] = -np.inf
            else:
                value[b, s] = _exact_window(opened, t, duration, bounds[s], ring, reference, b, s)


@numba.njit(cache=True)
def _exact_window(opened: Array, t: int, duration: Array, bound: int, ring: Array, reference: Array,
                  b: int, s: int) -> float:
    """log-sum-exp of ``opened[b, t-d, s] + duration[d, s]`` over the window of ``s``; moves the
    reference down to the window's largest opening when all lie ``MARGIN`` below it (the ring
    column's window is recomputed from ``opened``)."""
    longest = duration.shape[0]
    slot = t % longest
    reach = min(bound, t + 1)
    top, highest = -np.inf, -np.inf
    for d in range(reach):
        opening = opened[b, t - d, s]
        highest = max(highest, opening)
        top = max(top, opening + duration[d, s])
    if highest < reference[b, s] - MARGIN:
        reference[b, s] = highest
        for d in range(reach):
            ring[b, slot - d if d <= slot else slot - d + longest, s] = math.exp(opened[b, t - d, s] - highest)
    if top == -np.inf:
        return top
    total = 0.0
    for d in range(reach):
        total += math.exp(opened[b, t - d, s] + duration[d, s] - top)
    return top + math.log(total)
