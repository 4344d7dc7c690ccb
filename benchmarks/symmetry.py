"""``factorasm bench symmetry``: canonical keys and vocabulary look-ups up to symmetry.

Enumerates up to ``max_states`` reachable states, then times:

* **cold keys**: the canonical key of every state, on a copy of the model under a new name.
  Component fingerprints are cached per model fingerprint (``factorasm.assembly.symmetry``),
  and the name is part of it, so no fingerprint computed for the model (or an earlier copy)
  applies: every key is built from scratch. The library's cache is never touched.
* **warm keys**: the key of fresh copies of the same states of the model itself, whose
  component fingerprints the enumeration already cached (what a second pass over a vocabulary
  costs);
* **look-ups** of a randomly relabelled copy of each state (a seeded random element of the
  symmetry group), which exercises the exact equivalence search: the first pass (relabelled
  components not yet fingerprinted) and then warm repeats on fresh copies.

Each timed pass gets its own fresh state objects (keys are memoised per object), built before
the clock starts. Cold and warm passes are interleaved; figures are per second at the best and
the median pass.
"""

from __future__ import annotations

import random
import statistics
import time
import tomllib
from pathlib import Path

from factorasm.assembly import (
    AssemblyState,
    StateVocabulary,
    load_model,
    model_from_dict,
    reachable_states,
    relabel,
)


def bench_symmetry(model_path: str | Path, max_states: int, seed: int = 0, repeats: int = 3) -> dict[str, object]:
    """The figures of the module docstring as one JSON-ready dict."""
    model_path = Path(model_path)
    model = load_model(model_path)
    raw = tomllib.loads(model_path.read_text())
    rng = random.Random(seed)
    start = time.perf_counter()
    vocab = StateVocabulary(model, reachable_states(model, max_states=max_states))
    enumerate_s = time.perf_counter() - start
    states = list(vocab)

    def copies(target) -> list[AssemblyState]:
        return [AssemblyState(target, state.joints) for state in states]

    runs: dict[str, list[float]] = {"cold": [], "warm": []}
    for k in range(repeats):
        cold = copies(model_from_dict({**raw, "name": f"{model.name}_cold_copy_{k}"}, model_path))
        warm = copies(model)
        for name, batch in (("cold", cold), ("warm", warm)):
            start = time.perf_counter()
            for state in batch:
                state.canonical_key()
            runs[name].append(time.perf_counter() - start)

    relabelled = [_random_relabelling(state, rng) for state in states]
    lookups: list[float] = []
    hits = 0
    for k in range(repeats + 1):  # pass 0: the first look-ups of these relabellings
        batch = relabelled if k == 0 else [AssemblyState(model, s.joints) for s in relabelled]
        start = time.perf_counter()
        found = sum(vocab.index(state) == i for i, state in enumerate(batch))
        lookups.append(time.perf_counter() - start)
        hits = found if k == 0 else hits
    count = len(states)
    return {
        "benchmark": "symmetry", "model": model.name, "states": count, "seed": seed, "repeats": repeats,
        "enumerate_reachable_s": round(enumerate_s, 4),
        "keys_per_s": round(count / min(runs["cold"]), 1),
        "keys_per_s_median": round(count / statistics.median(runs["cold"]), 1),
        "keys_per_s_fingerprints_cached": round(count / min(runs["warm"]), 1),
        "keys_per_s_fingerprints_cached_median": round(count / statistics.median(runs["warm"]), 1),
        "relabelled_lookups_per_s_first_pass": round(count / lookups[0], 1),
        "relabelled_lookups_per_s": round(count / min(lookups[1:]), 1),
        "relabelled_lookups_per_s_median": round(count / statistics.median(lookups[1:]), 1),
        "relabelled_lookups_found": hits,
    }


def _random_relabelling(state: AssemblyState, rng: random.Random) -> AssemblyState:
    """``state`` under a random element of its model's symmetry group: identical parts permuted
    and each part turned by a random self-symmetry."""
    model = state.model
    part_map: dict[str, str] = {}
    for type_name in model.part_types:
        parts = list(model.parts_of_type(type_name))
        part_map.update(zip(parts, rng.sample(parts, len(parts))))
    elements = {p: rng.choice(model.type_of(p).group) for p in model.part_names}
    return relabel(state, part_map, elements)
