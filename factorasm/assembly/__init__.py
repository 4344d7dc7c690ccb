"""The assembly algebra: parts, contact points, joints, states, actions, symmetries, labels.

Section III of the paper: an assembly state is a kinematic constraint graph whose vertices are
parts and whose edges are joints between contact points; an action is the difference of two
states (``connect(s, ds) = s | ds``, ``disconnect(s, ds) = s - ds``).
"""

from factorasm.assembly.actions import Action
from factorasm.assembly.joints import Joint
from factorasm.assembly.model import AssemblyModel
from factorasm.assembly.modelfile import load_model, model_from_dict
from factorasm.assembly.parts import ContactPoint, MatingRule, PartType, SymmetryElement
from factorasm.assembly.state import AssemblyState
from factorasm.assembly.symmetry import CanonicalKey, relabel, states_equivalent
from factorasm.assembly.vocabulary import StateVocabulary, feasible_connections, reachable_states

__all__ = [
    "Action",
    "AssemblyModel",
    "AssemblyState",
    "CanonicalKey",
    "ContactPoint",
    "Joint",
    "MatingRule",
    "PartType",
    "StateVocabulary",
    "SymmetryElement",
    "feasible_connections",
    "load_model",
    "model_from_dict",
    "reachable_states",
    "relabel",
    "states_equivalent",
]
