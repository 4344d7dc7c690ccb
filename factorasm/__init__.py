"""factorasm: fine-grained assembly action recognition as one probabilistic model."""

from factorasm import _moved

__version__ = "0.1.0"

_moved.install()  # the module paths of the layout before issue 20, deprecated (factorasm._moved)
