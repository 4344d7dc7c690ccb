"""Our semi-Markov CRF against a peer implementation: torch-struct's SemiMarkovCRF (Rush 2020).

torch-struct is a test-only dependency (``pip install torch-struct``); without it this file is
skipped. See benchmarks/peer.py for how our model maps onto its potentials.
"""

from __future__ import annotations

import numpy as np
import pytest

torch_struct = pytest.importorskip("torch_struct")

from hypothesis import given
from hypothesis import strategies as st

from benchmarks.peer import (
    _distribution,
    peer_problem,
    time_torch_struct,
    torch_struct_batch_decode_segments,
    torch_struct_batch_log_partition,
    torch_struct_batch_potentials,
    torch_struct_decode_segments,
    torch_struct_log_partition,
    torch_struct_potentials,
)
from factorasm.segmental import SemiMarkovCRF, Transitions

TOL = 1e-9
IMPOSSIBLE = -1e4
"""torch-struct has no true -inf: with no possible labelling its log Z is about -1e5 or below."""


def random_crf(rng: np.random.Generator, num_states: int, longest: int) -> SemiMarkovCRF:
    """Dense or sparse transitions with some -inf off the diagonal, priors with some -inf,
    per-state max durations up to ``longest``, a duration distribution or none, random weights."""
    weights = rng.normal(size=(num_states, num_states))
    weights[rng.random(weights.shape) < 0.25] = -np.inf
    np.fill_diagonal(weights, -np.inf)
    if rng.random() < 0.3:
        src, dst = np.nonzero(np.isfinite(weights))
        transitions = Transitions.sparse(num_states, src, dst, weights[src, dst])
    else:
        transitions = Transitions.dense(weights)
    start, end = rng.normal(size=num_states), rng.normal(size=num_states)
    start[rng.random(num_states) < 0.15] = -np.inf
    end[rng.random(num_states) < 0.15] = -np.inf
    max_duration = rng.integers(1, longest + 1, size=num_states)
    durations = None
    if rng.random() < 0.5:
        durations = rng.normal(size=(num_states, int(max_duration.max()) + int(rng.integers(0, 3))))
    w_obs, w_seq, w_dur = rng.uniform(0.2, 2.0, size=3)
    return SemiMarkovCRF(transitions, start, end, max_duration, durations, w_obs=w_obs, w_seq=w_seq, w_dur=w_dur)


def random_scores(rng: np.random.Generator, num_frames: int, num_states: int) -> np.ndarray:
    scores = rng.normal(size=(num_frames, num_states)) * rng.uniform(0.5, 3.0)
    scores[rng.random(scores.shape) < 0.05] = -np.inf
    return scores


@st.composite
def problems(draw: st.DrawFn) -> tuple[SemiMarkovCRF, np.ndarray]:
    """T <= 12 frames, S <= 4 states, max durations up to T."""
    num_states = draw(st.integers(1, 4))
    num_frames = draw(st.integers(1, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return random_crf(rng, num_states, num_frames), random_scores(rng, num_frames, num_states)


def top_two(crf: SemiMarkovCRF, scores: np.ndarray) -> tuple[float, float]:
    """The two best labelling scores, by torch-struct's k-max semiring."""
    values = _distribution(torch_struct_potentials(crf, scores)).kmax(2).detach()
    return float(values[0, 0]), float(values[1, 0])


@given(problems())
def test_log_partition_equals_torch_struct(problem):
    crf, scores = problem
    ours = crf.log_partition(scores)
    theirs = torch_struct_log_partition(crf, scores)
    if ours == -np.inf:
        assert theirs < IMPOSSIBLE
    else:
        assert theirs == pytest.approx(ours, rel=TOL, abs=TOL)


@given(problems())
def test_decode_scores_equal_torch_struct_argmax(problem):
    crf, scores = problem
    if crf.log_partition(scores) == -np.inf:
        with pytest.raises(ValueError, match="no labelling"):
            torch_struct_decode_segments(crf, scores)
        return
    ours = crf.decode_segments(scores)
    theirs = torch_struct_decode_segments(crf, scores)
    assert theirs[0].start == 0 and theirs[-1].end == scores.shape[0] - 1
    assert crf.score(scores, theirs) == pytest.approx(crf.score(scores, ours), rel=TOL, abs=TOL)
    best, second = top_two(crf, scores)
    assert best == pytest.approx(crf.score(scores, ours), rel=TOL, abs=TOL)
    if best - second > 1e-6:  # a unique maximum: the segmentations themselves agree
        assert theirs == ours


@given(st.integers(1, 4), st.lists(st.integers(1, 10), min_size=1, max_size=4), st.integers(0, 2**32 - 1))
def test_batched_torch_struct_equals_ours_per_sequence(num_states, lengths, seed):
    rng = np.random.default_rng(seed)
    crf = random_crf(rng, num_states, max(lengths))
    batch = [random_scores(rng, length, num_states) for length in lengths]
    values = torch_struct_batch_log_partition(crf, batch)
    possible = []
    for scores, value in zip(batch, values):
        ours = crf.log_partition(scores)
        if ours == -np.inf:
            assert value < IMPOSSIBLE
        else:
            assert value == pytest.approx(ours, rel=TOL, abs=TOL)
            possible.append(scores)
    if possible:
        for scores, segments in zip(possible, torch_struct_batch_decode_segments(crf, possible)):
            assert crf.score(scores, segments) == pytest.approx(
                crf.score(scores, crf.decode_segments(scores)), rel=TOL, abs=TOL
            )


def test_equal_lengths_pass_through_torch_struct_lengths():
    rng = np.random.default_rng(3)
    crf = random_crf(rng, 3, 4)
    batch = [rng.normal(size=(6, 3)) for _ in range(3)]
    potentials, lengths = torch_struct_batch_potentials(crf, batch)
    values = _distribution(potentials, lengths).partition.detach().numpy()
    np.testing.assert_allclose(values, [crf.log_partition(s) for s in batch], rtol=TOL, atol=TOL)


def test_potentials_shape_and_convention():
    crf, scores = peer_problem(5, 3, 8, seed=2)
    potentials = torch_struct_potentials(crf, scores)
    assert potentials.shape == (1, 5, 6, 3, 3)  # K = min(D, T) + 1
    assert str(potentials.dtype) == "torch.float64"
    edges = potentials[0].numpy()
    assert np.isneginf(edges[:, 0]).all()  # duration 0 is never used
    assert np.isneginf(edges[0][:, :, 1:]).all()  # position 0's label is pinned to 0
    assert np.isneginf(edges[1:, :, np.arange(3), np.arange(3)]).all()  # no self-transitions
    assert np.isneginf(edges[3, 3:]).all()  # segments may not run past the last frame
    # A frame-0..1 segment in state 2 after nothing: start[2] + x[0, 2] + x[1, 2].
    assert edges[0, 2, 2, 0] == pytest.approx(scores[0, 2] + scores[1, 2])
    # A frame-3..4 segment in state 1 after state 0: A[0, 1] + x[3:5, 1] + end[1].
    assert edges[3, 2, 1, 0] == pytest.approx(-np.log(2) + scores[3:5, 1].sum())


def test_peer_problem_is_seeded_and_uniform():
    crf, scores = peer_problem(7, 4, 3, seed=5)
    again, same = peer_problem(7, 4, 3, seed=5)
    np.testing.assert_array_equal(scores, same)
    dense = crf.transitions.to_dense()
    np.testing.assert_allclose(np.exp(dense).sum(axis=1), 1.0)
    assert np.isneginf(np.diag(dense)).all()
    assert crf.log_partition(scores) == pytest.approx(again.log_partition(same))


def test_time_torch_struct_small_problem_and_timeout():
    timing = time_torch_struct(8, 3, 4, seed=1, timeout_s=60.0)
    assert timing is not None
    assert {k: timing[k] for k in ("T", "S", "D")} == {"T": 8, "S": 3, "D": 4}
    assert 0 <= timing["log_partition_s"] <= timing["log_partition_median_s"] < 60
    assert 0 <= timing["argmax_s"] <= timing["argmax_median_s"] < 60
    crf, scores = peer_problem(8, 3, 4, seed=1)  # the child's values are ours, warm runs included
    assert timing["log_partition"] == pytest.approx(crf.log_partition(scores), abs=TOL)
    assert timing["argmax_score"] == pytest.approx(crf.score(scores, crf.decode_segments(scores)), abs=TOL)
    assert time_torch_struct(8, 3, 4, seed=1, timeout_s=0.0) is None
