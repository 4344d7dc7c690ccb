"""The compiled duration-table windows and transition products against plain numpy, and the
segmental layer's one-way imports.

The oracle is the direct O(D * S) numpy window reduction the library used before the compiled
kernels (kept here only): ``W[:, t] = (+)_d opened[:, t-d+1] + dur[d-1]`` read straight off the
table. It is compared window by window (with drifting, jumping and cut openings that make the
log windows rebase and fall back to exact sums), and through the whole model: log Z, the
Viterbi score and path against the plain DP of ``benchmarks/reference_dp.py``, and the
posteriors against the same recursion run on the oracle's windows.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reference_dp import reference_dp
from factorasm.segmental import Posterior, SemiMarkovCRF, Transitions, semimarkov
from factorasm.segmental.semiring import Array, LogSemiring, MaxSemiring, Semiring
from factorasm.segmental.windows import table_windows

SEGMENTAL = Path(__file__).resolve().parents[2] / "factorasm" / "segmental"


class DirectWindows:
    """The test oracle: ``W[:, t] = (+)_d opened[:, t-d+1] (x) dur[d-1]`` in numpy."""

    def __init__(self, semiring: Semiring, opened: Array, duration: Array) -> None:
        self.semiring, self.opened, self.duration = semiring, opened, duration

    def push(self, t: int) -> None:
        """Nothing to keep."""

    def cut(self, mask: np.ndarray) -> None:
        """Nothing to do: the caller cut ``opened``."""

    def reduce(self, t: int) -> Array:
        reach = min(self.duration.shape[0], t + 1)
        return self.semiring.sum(self.opened[:, t::-1][:, :reach] + self.duration[None, :reach], axis=1)


def _duration_table(rng: np.random.Generator, bounds: np.ndarray, extreme: bool) -> Array:
    """(D, S) log durations, ``-inf`` beyond each bound and in some cells; ``extreme`` adds
    cells far below the rest (their windows' scaled sums underflow)."""
    longest, num_states = int(bounds.max()), bounds.size
    table = np.log(rng.dirichlet(np.ones(longest), size=num_states)).T
    table[rng.random(table.shape) < 0.2] = -np.inf
    if extreme:
        far = rng.random(table.shape) < 0.3
        table[far] = -rng.uniform(650, 1500, size=int(far.sum()))
    table[np.arange(longest)[:, None] >= bounds[None, :]] = -np.inf
    return table


def _drifting_openings(rng: np.random.Generator, size: int, num_frames: int, num_states: int) -> Array:
    """(B, T, S) openings that drift up and down by tens of nats a frame, jump by a thousand,
    and are sometimes ``-inf``: each state's reference must move up and down."""
    slope = rng.choice([-60.0, -5.0, 0.0, 5.0, 60.0], size=(size, 1, num_states))
    opened = slope * np.arange(num_frames)[None, :, None] + rng.normal(scale=3.0, size=(size, num_frames, num_states))
    jumps = rng.random(opened.shape) < 0.02
    opened[jumps] += rng.choice([-1000.0, 1000.0], size=int(jumps.sum()))
    opened[rng.random(opened.shape) < 0.1] = -np.inf
    return opened


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("semiring", [LogSemiring, MaxSemiring], ids=["log", "max"])
def test_the_compiled_windows_equal_the_direct_reduction(semiring, seed):
    """Frame by frame, as the recursion drives them: fill row t, push, cut (the caller sets the
    cut openings to -inf in the table), reduce; the oracle reads the table as it is then."""
    rng = np.random.default_rng(seed)
    size, num_frames, num_states = 3, 400, 7
    bounds = rng.integers(1, 40, size=num_states)
    duration = _duration_table(rng, bounds, extreme=seed % 2 == 1)
    longest = int(bounds.max())
    source = _drifting_openings(rng, size, num_frames, num_states)
    opened = np.full(source.shape, -np.inf)
    fast = table_windows(semiring, opened, duration, bounds)
    oracle = DirectWindows(semiring, opened, duration)
    for t in range(num_frames):
        opened[:, t] = source[:, t]
        fast.push(t)
        if rng.random() < 0.05:
            mask = rng.random((size, num_states)) < 0.5
            recent = opened[:, max(0, t - longest + 1):t + 1]
            recent[np.broadcast_to(mask[:, None, :], recent.shape)] = -np.inf
            fast.cut(mask)
        got, want = fast.reduce(t).copy(), oracle.reduce(t)
        np.testing.assert_array_equal(np.isneginf(got), np.isneginf(want))
        finite = np.isfinite(want)
        np.testing.assert_allclose(got[finite], want[finite], rtol=1e-13, atol=1e-9)


def test_the_log_windows_rebase_up_and_down_and_fall_back_exactly():
    """One state, D = 4: openings rising 100 nats a frame move the reference up (the stored
    values stay at most exp(MARGIN)); after a jump of +2000 leaves the window, the rest lies
    2000 below the reference, so the scaled sum underflows: the exact sum is used and the
    reference moves down to the window's maximum. A duration cell 1000 below the others makes a
    window whose only opening sits there underflow too (exact, no rebase)."""
    opened = np.full((1, 12, 1), -np.inf)
    duration = np.array([[0.0], [-1.0], [-1000.0], [-2.0]])
    window = table_windows(LogSemiring, opened, duration, np.array([4]))
    oracle = DirectWindows(LogSemiring, opened, duration)
    rows = [0.0, 100.0, 200.0, 300.0, 2300.0, 0.0, 1.0, 2.0, 3.0, -np.inf, -np.inf, -np.inf]
    references = []
    for t, row in enumerate(rows):
        opened[0, t, 0] = row
        window.push(t)
        value = window.reduce(t)[0, 0]
        assert value == pytest.approx(oracle.reduce(t)[0, 0], rel=1e-14, abs=1e-12), t
        assert window.ring.max() <= np.exp(300.0)
        references.append(float(window.reference[0, 0]))
    assert references[:5] == [0.0, 0.0, 0.0, 0.0, 2300.0]  # up: 300 is not more than MARGIN above 0
    assert references[6] == 2300.0  # t = 6: the window's best term is 2300 - 1000: exact, no rebase
    assert references[8] == 3.0  # down at t = 8, when the jump at t = 4 has left the window


def _medium_problem(rng: np.random.Generator, num_states: int, num_frames: int, sparse: bool,
                    durations: str) -> tuple[SemiMarkovCRF, Array]:
    """A random CRF with -inf transitions, priors and scores, per-state bounds, some states
    scored ~ -50 a frame, and a duration table (``"table"``, ``"extreme"`` with cells far
    below the rest, ``"zero_weight"`` for w_dur = 0) or none (``"uniform"`` with more distinct
    bounds than the blocked windows take, so the table windows run)."""
    weights = rng.normal(size=(num_states, num_states))
    weights[rng.random(weights.shape) < 0.3] = -np.inf
    np.fill_diagonal(weights, -np.inf)
    transitions: Transitions | Array = weights
    if sparse:
        src, dst = np.nonzero(np.isfinite(weights))
        transitions = Transitions.sparse(num_states, src, dst, weights[src, dst])
    bounds = rng.choice(np.arange(1, 60), size=num_states, replace=False)
    table = None if durations == "uniform" else _duration_table(rng, bounds, durations == "extreme").T
    start, end = rng.normal(size=num_states), rng.normal(size=num_states)
    start[rng.random(num_states) < 0.2] = -np.inf
    end[rng.random(num_states) < 0.2] = -np.inf
    crf = SemiMarkovCRF(transitions, start, end, bounds, table, w_obs=rng.uniform(0.5, 2), w_seq=rng.uniform(0.5, 2),
                        w_dur=0.0 if durations == "zero_weight" else rng.uniform(0.5, 2))
    scores = rng.normal(size=(num_frames, num_states)) * 2
    scores[:, rng.random(num_states) < 0.3] -= 50.0
    scores[rng.random(scores.shape) < 0.03] = -np.inf
    return crf, scores


CASES = [(sparse, durations) for sparse in (False, True) for durations in ("table", "extreme", "zero_weight", "uniform")]


@pytest.mark.parametrize(("sparse", "durations"), CASES)
def test_log_partition_and_viterbi_equal_the_plain_dp(sparse, durations):
    rng = np.random.default_rng(11)
    for _ in range(3):
        crf, scores = _medium_problem(rng, int(rng.integers(9, 14)), int(rng.integers(150, 300)), sparse, durations)
        log_z, viterbi = reference_dp(crf, scores, "log"), reference_dp(crf, scores, "max")
        assert np.isfinite(log_z.value)
        assert crf.log_partition(scores) == pytest.approx(log_z.value, rel=1e-12, abs=1e-9)
        path = crf.decode_segments(scores)
        assert path == viterbi.segments  # continuous scores: no ties
        assert crf.score(scores, path) == pytest.approx(viterbi.value, rel=1e-12, abs=1e-9)


@pytest.mark.parametrize(("sparse", "durations"), CASES)
def test_posteriors_of_a_batch_equal_those_of_the_direct_windows(sparse, durations, monkeypatch):
    """Frame, start and end marginals and the expected terms of a padded batch with lengths,
    fast kernels against the same recursion on the numpy oracle's windows."""
    rng = np.random.default_rng(5)
    crf, scores = _medium_problem(rng, 10, 250, sparse, durations)
    lengths = np.array([250, 131, 40])
    batch = np.stack([scores, np.roll(scores, 37, axis=0), scores[::-1]])
    fast = Posterior(crf, batch, lengths)
    with monkeypatch.context() as patch:
        patch.setattr(semimarkov, "table_windows", lambda semiring, opened, duration, bounds: DirectWindows(
            semiring, opened, duration))
        slow = Posterior(crf, batch, lengths)
    np.testing.assert_allclose(fast.log_partition, slow.log_partition, rtol=1e-12)
    for got, want in zip(fast.marginals(), slow.marginals()):
        np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(fast.expected_terms(), slow.expected_terms(), rtol=1e-9, atol=1e-7)
    for item, length in enumerate(lengths):
        assert crf.log_partition(batch[item, :length]) == pytest.approx(fast.log_partition[item], rel=1e-12)


@pytest.mark.parametrize("sparse", [False, True])
def test_the_transition_products_equal_numpy(sparse):
    """Both semirings' products, including rows that are -inf, states nothing enters, and
    rows so spread out that the scaled log product underflows to 0 or to a subnormal number
    (exact fallback)."""
    rng = np.random.default_rng(3)
    num_states = 40
    weights = rng.normal(size=(num_states, num_states)) * 3
    weights[rng.random(weights.shape) < (0.8 if sparse else 0.2)] = -np.inf
    weights[:, 7] = -np.inf  # nothing enters state 7
    weights[:, 9] = -np.inf  # into state 9: 1 -> 9 is 40 nats below 2 -> 9 (see row 5)
    weights[1, 9], weights[2, 9] = -40.0, 0.0
    np.fill_diagonal(weights, -np.inf)
    src, dst = np.nonzero(np.isfinite(weights))
    transitions = Transitions.sparse(num_states, src, dst, weights[src, dst]) if sparse else Transitions.dense(weights)
    assert transitions.is_sparse == sparse
    alpha = rng.normal(size=(6, num_states)) * 10
    alpha[1] = -np.inf
    alpha[2, rng.random(num_states) < 0.5] = -np.inf
    alpha[3, : num_states // 2] -= 2000.0  # half the states far below the row's maximum
    alpha[4] = -np.inf
    alpha[4, 0] = -5000.0
    alpha[5] = -np.inf  # state 0 sets the scale, state 1 reaches 9: a subnormal scaled product
    alpha[5, 0], alpha[5, 1] = 0.0, -700.0
    terms = alpha[:, :, None] + weights[None]
    np.testing.assert_array_equal(MaxSemiring.matmul(alpha, transitions), terms.max(axis=1))
    with np.errstate(divide="ignore"):
        want = np.logaddexp.reduce(terms, axis=1)
    got = LogSemiring.matmul(alpha, transitions)
    np.testing.assert_array_equal(np.isneginf(got), np.isneginf(want))
    np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-13)


# ------------------------------------------------------------------------ import layering
LAYERS = [
    {"kernels", "segments", "chain"},
    {"semiring"},
    {"durations", "transitions", "windows"},
    {"semimarkov"},
    {"posterior", "fitting"},
    {"learning"},
]
"""Each module of factorasm/segmental imports only from the layers before its own (the package
``__init__`` re-exports them all): the recursion and its result types below their users."""


def test_segmental_imports_go_one_way():
    layer_of = {name: k for k, names in enumerate(LAYERS) for name in names}
    assert set(layer_of) == {p.stem for p in SEGMENTAL.glob("*.py")} - {"__init__"}
    for module, layer in layer_of.items():
        tree = ast.parse((SEGMENTAL / f"{module}.py").read_text())
        imported = set()
        for node in ast.walk(tree):  # lazy imports inside functions count too
            if isinstance(node, ast.ImportFrom) and node.module == "factorasm.segmental":
                imported |= {alias.name for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("factorasm.segmental."):
                imported.add(node.module.rsplit(".", 1)[1])
            elif isinstance(node, ast.Import):
                imported |= {a.name.rsplit(".", 1)[1] for a in node.names if a.name.startswith("factorasm.segmental.")}
        upward = {name for name in imported if layer_of[name] >= layer and name != module}
        assert not upward, f"segmental/{module}.py imports {sorted(upward)} from its own or a higher layer"
