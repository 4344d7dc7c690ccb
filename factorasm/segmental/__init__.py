"""The semi-Markov layer: exact segmental inference over (T, S) log-score arrays."""

from factorasm.segmental.semimarkov import (
    Marginals,
    Segment,
    SemiMarkovCRF,
    fit_crf,
    labels_to_segments,
    segments_to_labels,
)
from factorasm.segmental.transitions import Transitions

__all__ = ["Marginals", "Segment", "SemiMarkovCRF", "Transitions", "fit_crf", "labels_to_segments", "segments_to_labels"]
