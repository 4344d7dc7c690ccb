"""The strongest reasonable GTSAM formulation of the pose-graph factor: one Pose3 per component.

The library's GTSAM path (:mod:`factorasm.factors.gtsam_graph`) keeps one ``Pose3`` per part
and stands for a rigid joint with a ``BetweenFactorPose3`` of sigma 1e-5: general (it takes
compliant joints and robust noise), but it optimises 6n variables where a rigid component has
6, and conditions its Hessian with 1e10 weights. A GTSAM user who knew the joints were rigid
would write this instead (Dellaert & Kaess, "Factor Graphs for Robot Perception", Foundations
and Trends in Robotics, 2017; GTSAM's ``PriorFactor``):

* one variable ``X`` (``gtsam.Pose3``, ``T_world_root``) per rigid component;
* per observed part ``k`` with offset ``O_k = T_root_k`` and observation ``z_k``, one standard
  ``PriorFactorPose3`` on ``X`` with measurement ``z_k O_k^-1``. The factor's model
  ``z_k = X O_k Exp(xi)``, ``xi ~ N(0, Sigma)``, implies

      z_k O_k^-1 = X O_k Exp(xi) O_k^-1 = X Exp(Ad_{O_k} xi),

  so the noise is transported exactly: covariance ``Ad_{O_k} Sigma Ad_{O_k}^T``. GTSAM's Pose3
  tangent order is ``[omega, v]`` (rotation first) and ``Pose3.AdjointMap()`` is
  ``[[R, 0], [t^ R, R]]`` with ``T Exp(xi) T^-1 = Exp(Ad_T xi)`` (checked in the tests), the
  same as :func:`factorasm.geometry.lie.adjoint`. ``det Ad = 1``, so the normaliser is unchanged.
* Levenberg-Marquardt with GTSAM's default ``LevenbergMarquardtParams`` (relative and absolute
  error tolerance 1e-5, at most 100 iterations), started at the pose that fits the first
  observed part exactly (``z_k O_k^-1``): an initial estimate of its own, not the fast path's.
* the Laplace evidence, as in :mod:`factorasm.factors.evidence`:

      -log V - E(X*) - sum_k 1/2 log|2 pi Sigma_k| + 6/2 log 2 pi - 1/2 log|H|,

  ``E`` GTSAM's graph error at the optimum and ``H`` (6 x 6) the Hessian of the linearised graph.

Reuse across frames, as far as GTSAM's Python API allows: noise models are built once per
(component, part); one ``NonlinearFactorGraph`` is kept per (component, pattern of seen parts)
and each frame only replaces its factors (``graph.replace``: a ``PriorFactorPose3``'s measurement
is immutable, so the factor objects themselves are new each frame); one ``Values`` is updated in
place for the start. Like the fast path, each distinct component is scored once per frame however
many states (and symmetric variants) contain it; a state scores the max over its variants.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from factorasm.assembly import AssemblyState
from factorasm.assembly.symmetry import state_variants
from factorasm.data.format.observations import PoseObservations
from factorasm.factors.base import same_model
from factorasm.factors.components import Component, ComponentIndex
from factorasm.factors.evidence import LOG_2PI, log_prior_volume
from factorasm.geometry.lie import adjoint
from factorasm.geometry.se3 import invert

Array = NDArray[np.float64]
KEY = 0
"""The one variable of every component graph."""


def transported_covariance(offset: Array, covariance: Array) -> Array:
    """(6, 6) ``Ad_O Sigma Ad_O^T``: the covariance of ``z O^-1`` in the right-multiplied
    ``[omega, v]`` tangent of ``X`` when ``z = X O Exp(xi)``, ``xi ~ N(0, Sigma)``."""
    ad = adjoint(offset)
    return ad @ covariance @ ad.T


class _SizeGroup:
    """The components of one size n > 1: ``columns`` (C,) in the component table, ``parts``
    (C, n) model part indices, ``inverse_offsets`` (C, n, 4, 4) ``O_k^-1``, ``noise`` [C][n]
    GTSAM noise models and ``normaliser`` (C, n) ``1/2 log|2 pi Sigma_k|``."""

    def __init__(self, columns: list[int], components: list[Component], covariance: Array) -> None:
        self.columns = np.array(columns)
        self.parts = np.array([c.parts for c in components])
        self.inverse_offsets = invert(np.stack([c.offsets for c in components]))
        self.noise: list[list[gtsam.noiseModel.Base]] = []
        normaliser = []
        for component in components:
            transported = [transported_covariance(o, covariance) for o in component.offsets]
            self.noise.append([gtsam.noiseModel.Gaussian.Covariance(s) for s in transported])
            normaliser.append([0.5 * (6 * LOG_2PI + np.linalg.slogdet(s)[1]) for s in transported])
        self.normaliser = np.array(normaliser)


class ComponentGraphScorer:
    """(T, S) pose-graph log-evidence of ``states`` with one ``Pose3`` per rigid component
    (module docstring), for isotropic observation noise ``sigma_rot`` (rad) / ``sigma_trans``
    (m) and a free body's prior translation volume ``prior_volume_m3``: the scores of
    ``PoseGraphFactor(backend="fast")`` with the same settings and ``symmetry="max"``.

    Construction (the variants, the distinct components, the noise models) depends on the
    states only; :meth:`score` does the per-frame work.
    """

    def __init__(self, states: Sequence[AssemblyState], sigma_rot: float, sigma_trans: float,
                 prior_volume_m3: float, params: gtsam.LevenbergMarquardtParams | None = None) -> None:
        self.model = same_model(states)
        self.params = params if params is not None else gtsam.LevenbergMarquardtParams()
        self.log_volume = log_prior_volume(prior_volume_m3)
        index = ComponentIndex()
        variant_keys = [[index.add(v) for v in state_variants(state)] for state in states]
        column = {key: k for k, (key, _) in enumerate(index)}
        self.components = [component for _, component in index]
        rows = [[column[key] for key in keys] for group in variant_keys for keys in group]
        self.incidence = sparse.csr_matrix(
            (np.ones(sum(map(len, rows))), np.concatenate([np.array(r, dtype=np.intp) for r in rows]),
             np.cumsum([0] + [len(r) for r in rows])), shape=(len(rows), len(self.components)))
        self.first_variant = np.cumsum([0] + [len(group) for group in variant_keys[:-1]])
        self.num_variants = len(rows)
        covariance = np.diag([sigma_rot**2] * 3 + [sigma_trans**2] * 3)
        by_size: dict[int, list[int]] = {}
        for k, component in enumerate(self.components):
            by_size.setdefault(component.size, []).append(k)
        self.singleton_columns = np.array(by_size.pop(1, []), dtype=np.intp)
        self.singletons = np.array([self.components[k].parts[0] for k in self.singleton_columns], dtype=np.intp)
        self.groups = [_SizeGroup(ks, [self.components[k] for k in ks], covariance) for ks in by_size.values()]
        self._graphs: dict[tuple[int, int, bytes], gtsam.NonlinearFactorGraph] = {}
        self._values = gtsam.Values()
        self._values.insert(KEY, gtsam.Pose3())

    @property
    def num_components(self) -> int:
        """Distinct components over every variant of every state (singletons included)."""
        return len(self.components)

    def component_evidence(self, observations: PoseObservations) -> Array:
        """(K, T) log-evidence of every distinct component at every frame (0 where none of
        its parts is seen; exactly ``-log V`` for a seen single part)."""
        obs = observations.for_model(self.model)
        evidence = np.zeros((len(self.components), obs.num_frames))
        evidence[self.singleton_columns] = np.where(obs.observed[:, self.singletons].T, -self.log_volume, 0.0)
        for t in range(obs.num_frames):
            for g, group in enumerate(self.groups):
                measurements = obs.poses[t, group.parts] @ group.inverse_offsets  # (C, n, 4, 4): z_k O_k^-1
                seen = obs.observed[t, group.parts]  # (C, n)
                for c in np.flatnonzero(seen.any(axis=1)):
                    evidence[group.columns[c], t] = self._component(g, group, c, measurements[c], seen[c])
        return evidence

    def score(self, observations: PoseObservations) -> Array:
        """(T, S) log-evidence of each state: per variant the sum over its components, then
        the max over the state's variants."""
        per_variant = np.asarray(self.incidence @ self.component_evidence(observations))  # (V, T)
        return np.maximum.reduceat(per_variant, self.first_variant, axis=0).T

    def _component(self, g: int, group: _SizeGroup, c: int, measurements: Array, seen: NDArray[np.bool_]) -> float:
        """One component's Laplace evidence in one frame (module docstring)."""
        parts = np.flatnonzero(seen)
        key = (g, c, seen.tobytes())
        graph = self._graphs.get(key)
        factors = [gtsam.PriorFactorPose3(KEY, gtsam.Pose3(measurements[k]), group.noise[c][k]) for k in parts]
        if graph is None:
            graph = self._graphs[key] = gtsam.NonlinearFactorGraph()
            for factor in factors:
                graph.add(factor)
        else:
            for slot, factor in enumerate(factors):
                graph.replace(slot, factor)
        self._values.update(KEY, gtsam.Pose3(measurements[parts[0]]))
        result = gtsam.LevenbergMarquardtOptimizer(graph, self._values, self.params).optimize()
        log_det = np.linalg.slogdet(graph.linearize(result).hessian()[0])[1]
        return float(-self.log_volume - graph.error(result) - group.normaliser[c, parts].sum()
                     + 3.0 * LOG_2PI - 0.5 * log_det)
