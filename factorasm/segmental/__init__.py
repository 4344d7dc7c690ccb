"""The semi-Markov layer: exact segmental inference over (T, S) log-score arrays."""

from factorasm.segmental.durations import FAMILIES as DURATION_FAMILIES
from factorasm.segmental.durations import fit_duration_log_prob
from factorasm.segmental.fitting import fit_crf
from factorasm.segmental.posterior import Marginals, Posterior, marginals
from factorasm.segmental.segments import Segment, labels_to_segments, segments_to_labels
from factorasm.segmental.semimarkov import SemiMarkovCRF
from factorasm.segmental.transitions import Transitions

__all__ = [
    "DURATION_FAMILIES", "Marginals", "Posterior", "Segment", "SemiMarkovCRF", "Transitions", "fit_crf",
    "fit_duration_log_prob", "labels_to_segments", "marginals", "segments_to_labels",
]
