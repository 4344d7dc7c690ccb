"""Observation factors: per-frame log-scores of hypothesised assembly states."""

from factorasm.factors.base import FACTORS, Factor, factors_from_model, make_factor, register_factor
from factorasm.factors.image.factor import TemplateRegistrationFactor
from factorasm.factors.imu.factor import ImuConnectionFactor
from factorasm.factors.pairwise import PairwiseTranslationFactor
from factorasm.factors.pose_graph import PoseGraphFactor

__all__ = ["FACTORS", "Factor", "ImuConnectionFactor", "PairwiseTranslationFactor", "PoseGraphFactor",
           "TemplateRegistrationFactor", "factors_from_model", "make_factor", "register_factor"]
