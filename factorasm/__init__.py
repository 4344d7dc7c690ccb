"""factorasm: fine-grained assembly action recognition as one probabilistic model."""

__version__ = "0.1.0"
