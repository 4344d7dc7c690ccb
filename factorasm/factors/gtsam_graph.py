"""The same log-evidence as :mod:`factorasm.factors.evidence`, from a GTSAM pose graph.

Per frame and component: one ``Pose3`` variable per part; a ``PriorFactorPose3`` per observed
part (Gaussian noise, a per-frame covariance, or a robust Huber/Cauchy M-estimator on top);
a ``BetweenFactorPose3`` per joined pair with the model's nominal ``T_a_b``. Rigid joints are
between-factors of a spanning tree with a tight noise (``TIGHT_SIGMA``), whose normalisers and
Hessian terms cancel in the limit, so the evidence tends to the rigid closed form; compliant
joints are between-factors on every joined pair with their own noise (a spring per pair, a
model of its own; pairs held by several joints get one). Levenberg-Marquardt starts from a
given component pose (the factor passes the closed-form optimum; the tests also start it from
the identity and from a perturbed truth); the score is the Laplace evidence

    -n_c log V - E - sum_f 1/2 log|2 pi Sigma_f| + 6 n / 2 log 2 pi - 1/2 log|H|

for ``n`` pose variables, ``E`` = GTSAM's graph error (robust loss included), ``Sigma_f`` each
factor's noise covariance (a robust factor counts its Gaussian base: an approximation, since the
robust density has another normaliser) and ``H`` the Hessian of the linearised graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from factorasm.factors.components import Component
from factorasm.factors.evidence import LOG_2PI

Array = NDArray[np.float64]
TIGHT_SIGMA = 1e-5
"""Noise (rad and m) of the between-factors that stand for rigid joints."""


@dataclass(frozen=True)
class GraphNoise:
    """Noise settings of the GTSAM path: observation sigmas, joints, robust loss."""

    sigma_rot: float
    sigma_trans: float
    compliant: bool
    joint_sigma_rot: float
    joint_sigma_trans: float
    robust: str
    robust_k: float

    def observation(self, covariance: Array | None) -> tuple[gtsam.noiseModel.Base, float]:
        """A prior's noise model and its normaliser ``1/2 log|2 pi Sigma|``."""
        if covariance is not None and np.isfinite(covariance).all():
            sym = (covariance + covariance.T) / 2
            base, log_det = gtsam.noiseModel.Gaussian.Covariance(sym), np.linalg.slogdet(sym)[1]
        else:
            sigmas = np.array([self.sigma_rot] * 3 + [self.sigma_trans] * 3)
            base, log_det = gtsam.noiseModel.Diagonal.Sigmas(sigmas), 2 * np.log(sigmas).sum()
        return self._robust(base), 0.5 * (6 * LOG_2PI + log_det)

    def joint(self) -> tuple[gtsam.noiseModel.Base, float]:
        """A between-factor's noise model and normaliser."""
        rot, trans = (self.joint_sigma_rot, self.joint_sigma_trans) if self.compliant else (TIGHT_SIGMA, TIGHT_SIGMA)
        sigmas = np.array([rot] * 3 + [trans] * 3)
        return gtsam.noiseModel.Diagonal.Sigmas(sigmas), 0.5 * (6 * LOG_2PI + 2 * np.log(sigmas).sum())

    def _robust(self, base: gtsam.noiseModel.Base) -> gtsam.noiseModel.Base:
        if self.robust == "none":
            return base
        estimator = {"huber": gtsam.noiseModel.mEstimator.Huber, "cauchy": gtsam.noiseModel.mEstimator.Cauchy}
        return gtsam.noiseModel.Robust.Create(estimator[self.robust].Create(self.robust_k), base)


class GraphBuilder:
    """Accumulates components of one frame into one factor graph and scores it."""

    def __init__(self, noise: GraphNoise, log_volume: float) -> None:
        self.noise, self.log_volume = noise, log_volume
        self.graph = gtsam.NonlinearFactorGraph()
        self.values = gtsam.Values()
        self.normaliser = 0.0
        self.variables = 0
        self.components = 0
        self._joint_noise = noise.joint()

    def add(self, component: Component, poses: Array, observed: NDArray[np.bool_],
            covariance: Array | None, start: Array) -> None:
        """Add a component seen in this frame: ``poses`` (n, 4, 4), ``observed`` (n,),
        ``covariance`` (n, 6, 6) or None, ``start`` (4, 4) the component pose that
        Levenberg-Marquardt starts from (any; part ``k`` starts at ``start @ offsets[k]``, so
        the joints hold at the start)."""
        first = self.variables
        for k in range(component.size):
            self.values.insert(first + k, gtsam.Pose3(start @ component.offsets[k]))
            if observed[k]:
                model, normaliser = self.noise.observation(None if covariance is None else covariance[k])
                self.graph.add(gtsam.PriorFactorPose3(first + k, gtsam.Pose3(poses[k]), model))
                self.normaliser += normaliser
        joint_model, joint_normaliser = self._joint_noise
        for i, j in component.edges if self.noise.compliant else component.tree:
            self.graph.add(gtsam.BetweenFactorPose3(first + i, first + j, gtsam.Pose3(component.relative(i, j)), joint_model))
            self.normaliser += joint_normaliser
        self.variables += component.size
        self.components += 1

    def evidence(self) -> float:
        """Optimise (Levenberg-Marquardt) and return the Laplace log-evidence (module docstring)."""
        if not self.components:
            return 0.0
        params = gtsam.LevenbergMarquardtParams()
        params.setRelativeErrorTol(1e-12)
        params.setAbsoluteErrorTol(1e-12)
        params.setMaxIterations(100)
        result = gtsam.LevenbergMarquardtOptimizer(self.graph, self.values, params).optimize()
        hessian = self.graph.linearize(result).hessian()[0]
        log_det = np.linalg.slogdet(hessian)[1]
        return float(-self.components * self.log_volume - self.graph.error(result) - self.normaliser
                     + 3.0 * self.variables * LOG_2PI - 0.5 * log_det)


def component_evidence_over_frames(
    component: Component, poses: Array, observed: NDArray[np.bool_], covariance: Array | None,
    starts: Array, noise: GraphNoise, log_volume: float,
) -> Array:
    """(T,) log-evidence of one component, one graph per frame in which any part is seen.

    ``poses`` (T, n, 4, 4), ``observed`` (T, n), ``covariance`` (T, n, 6, 6) or None,
    ``starts`` (T, 4, 4) the component poses to start from (the factor passes the closed-form
    ones). Where the hypothesis fits, starts from the identity reached the closed form's
    optimum in all but 1 of 17,739 chair component-frames measured (that one 178 degrees away,
    near the cut locus of ``Log``); where it fits badly, different starts can reach different
    local optima (``tests/test_pose_graph.py``).
    """
    values = np.zeros(poses.shape[0])
    for t in np.flatnonzero(observed.any(axis=1)):
        builder = GraphBuilder(noise, log_volume)
        builder.add(component, poses[t], observed[t], None if covariance is None else covariance[t], starts[t])
        values[t] = builder.evidence()
    return values

