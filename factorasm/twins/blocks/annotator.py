"""What the blocks twin's annotator marks: an action's boundaries from what a person sees.

Nothing here reads a physical event (a snap, an unsnap): the annotator sees the hand set off and
the hand leave the brick, and marks them a little off, with a habit of their own for the end.
"""

from __future__ import annotations

import numpy as np


def annotate(seen_start: float, seen_end: float, previous_end: float, habit: float, jitter: float,
             rng: np.random.Generator) -> tuple[float, float]:
    """An annotator's boundaries (s, to the millisecond) of an action they see start at
    ``seen_start`` (the hand sets off) and end at ``seen_end`` (the hand has opened): the end
    ``habit`` s later, each boundary off by ``U(-jitter, jitter)``, the start at least 50 ms
    after the previous label's end. Reads no physical event but what a person sees."""
    error = rng.uniform(-jitter, jitter, 2)
    return round(max(seen_start + error[0], previous_end + 0.05), 3), round(seen_end + habit + error[1], 3)
