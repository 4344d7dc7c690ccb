"""The pose-graph observation factor: each hypothesis's part poses as a GTSAM pose graph,
scored by its Laplace log-evidence (see :mod:`factorasm.factors.evidence` for the model).

A state's score is the sum over its connected components (they share no variable), each
distinct component evaluated once for all frames however many states contain it. With
identical or symmetric parts, a vocabulary state stands for all its labelled variants (beams
swapped, a beam turned): the observations name physical parts, so each variant predicts
different poses. The state's score is the evidence of its best variant (``symmetry="max"``,
default): states that the observations cannot tell apart then tie exactly. The alternative
``"logsumexp"`` is the mixture evidence ``log (1/K) sum_k p(y | variant_k)`` (each labelling a
priori equally likely); it is never below the max minus ``log K``, but it also separates states
by how many of their variants fit, a prior effect: on the chair with 30% of parts hidden (an
unseen beam fits either way round) it ranked another state above the true one by exactly
``log 2`` in 30% of frames (``factorasm bench identify``), where the max ties them.
``"representative"`` scores the stored labelling only. ``"turns"`` is for observations that
name their parts (a detector that tells bricks apart by colour) but report each part's frame
only up to its own symmetry: no parts are swapped, and each observed frame is turned to fit the
hypothesis (:mod:`factorasm.factors.turns`).

Backends: ``"fast"``, the batched closed form (rigid joints, Gaussian noise, no per-frame
covariances); ``"gtsam"``, Levenberg-Marquardt on a GTSAM graph per frame and component;
``"auto"`` (default) takes the fast path exactly where it is valid. Asking for ``"fast"`` where
it is not is an error, never a silent approximation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from factorasm.assembly import AssemblyModel, AssemblyState
from factorasm.assembly.symmetry import state_variants
from factorasm.data.format.observations import PoseObservations
from factorasm.errors import FactorConfigError
from factorasm.factors.base import Factor, check_choice, check_positive, register_factor, same_model
from factorasm.factors.components import Component, ComponentIndex, ComponentKey
from factorasm.factors.evidence import (
    information,
    log_prior_volume,
    procrustes_start,
    rigid_component_evidence,
)
from factorasm.factors.gtsam_graph import GraphBuilder, GraphNoise, component_evidence_over_frames
from factorasm.factors.terms import LinearTerms
from factorasm.factors.turns import model_turns, turn_covariance, turn_to_hypothesis

Array = NDArray[np.float64]
SYMMETRY_CHOICES = ("max", "logsumexp", "representative", "turns")
ROBUST_DEFAULT_K = {"huber": 1.345, "cauchy": 2.3849}
"""The usual 95%-efficiency constants of the Huber and Cauchy M-estimators."""


@register_factor
@dataclass
class PoseGraphFactor(Factor):
    """Laplace log-evidence of a pose graph per (frame, hypothesis).

    Parameters: observation noise ``sigma_rot_deg`` / ``sigma_trans_m`` (used where the
    observations carry no covariance, or ``use_covariance`` is off); ``joints`` ``"rigid"`` or
    ``"compliant"`` (then ``joint_sigma_rot_deg`` / ``joint_sigma_trans_m``); ``robust``
    ``"none"``, ``"huber"`` or ``"cauchy"`` with ``robust_k`` (default 1.345 / 2.3849, in
    whitened units); ``prior_volume_m3``, the translation volume of a free body's uniform prior;
    ``symmetry`` ``"max"``, ``"logsumexp"``, ``"representative"`` or ``"turns"``; ``backend`` ``"auto"``,
    ``"fast"`` or ``"gtsam"``.
    """

    name: ClassVar[str] = "pose_graph"
    sigma_rot_deg: float = 2.0
    sigma_trans_m: float = 0.01
    joints: str = "rigid"
    joint_sigma_rot_deg: float = 1.0
    joint_sigma_trans_m: float = 0.005
    robust: str = "none"
    robust_k: float | None = None
    prior_volume_m3: float = 8.0
    symmetry: str = "max"
    backend: str = "auto"
    use_covariance: bool = True

    def __post_init__(self) -> None:
        for field in ("sigma_rot_deg", "sigma_trans_m", "joint_sigma_rot_deg", "joint_sigma_trans_m", "prior_volume_m3"):
            setattr(self, field, check_positive(getattr(self, field), field))
        check_choice(self.joints, "joints", ("rigid", "compliant"))
        check_choice(self.robust, "robust", ("none", "huber", "cauchy"))
        check_choice(self.symmetry, "symmetry", SYMMETRY_CHOICES)
        check_choice(self.backend, "backend", ("auto", "fast", "gtsam"))
        check_choice(self.use_covariance, "use_covariance", (True, False))
        if self.robust_k is not None:
            self.robust_k = check_positive(self.robust_k, "robust_k")

    # ------------------------------------------------------------------ backend choice
    def fast_path_problem(self, observations: PoseObservations) -> str | None:
        """Why the closed form would be wrong for these settings and observations (None: valid)."""
        if self.joints != "rigid":
            return "compliant joints"
        if self.robust != "none":
            return f"{self.robust} robust noise"
        if self.use_covariance and observations.covariance is not None and np.isfinite(observations.covariance).any():
            return "per-frame observation covariances"
        return None

    def resolved_backend(self, observations: PoseObservations) -> str:
        """``"fast"`` or ``"gtsam"`` for these observations (an error if ``"fast"`` is invalid)."""
        problem = self.fast_path_problem(observations)
        if self.backend == "fast" and problem:
            raise FactorConfigError(f"backend='fast' is invalid with {problem}; use 'auto' or 'gtsam'", "backend")
        if self.backend == "auto":
            return "gtsam" if problem else "fast"
        return self.backend

    # ------------------------------------------------------------------------- scoring
    linear: ClassVar[tuple[str, ...]] = ("log_prior_volume_m3",)

    def score(self, observations: PoseObservations, states: Sequence[AssemblyState]) -> Array:
        """(T, S) log-evidence of each state at each frame (module docstring)."""
        return self.linear_terms(observations, states).scores(self.linear_values())

    def linear_terms(self, observations: PoseObservations, states: Sequence[AssemblyState]) -> LinearTerms:
        """Each observed component contributes ``-log V`` (``V`` its prior volume), so per
        variant the evidence is ``E_1 - n log V_trans``: ``E_1`` the evidence at
        ``prior_volume_m3 = 1`` and ``n`` (T,) the number of components with a part seen."""
        model = same_model(states)
        obs = observations.for_model(model)
        backend = self.resolved_backend(obs)
        index = ComponentIndex()
        keys = [[index.add(v) for v in self._variants(state)] for state in states]
        evidence = self._evaluate(index, obs, backend, log_prior_volume(1.0), self._turns(model))
        seen = {key: obs.observed[:, list(component.parts)].any(axis=1) for key, component in index}
        per_state = [(np.stack([sum(evidence[k] for k in variant) for variant in group]),
                      {"log_prior_volume_m3": -np.stack([sum(seen[k] for k in variant) for variant in group]).astype(float)})
                     for group in keys]
        return LinearTerms.stack(per_state, LinearTerms.combination(self.symmetry))

    def linear_values(self) -> dict[str, float]:
        """``{"log_prior_volume_m3": log prior_volume_m3}``."""
        return {"log_prior_volume_m3": float(np.log(self.prior_volume_m3))}

    def with_linear_values(self, values: Mapping[str, float]) -> PoseGraphFactor:
        """A copy with ``prior_volume_m3 = exp(values["log_prior_volume_m3"])``."""
        return dataclasses.replace(self, prior_volume_m3=float(np.exp(values["log_prior_volume_m3"])))

    def score_per_hypothesis(self, observations: PoseObservations, states: Sequence[AssemblyState]) -> Array:
        """The same scores with GTSAM and no sharing: one graph per frame and labelled variant,
        holding all its observed components (the naive reference the benchmark compares with)."""
        model = same_model(states)
        obs = observations.for_model(model)
        noise, log_volume, turns = self._noise(), log_prior_volume(self.prior_volume_m3), self._turns(model)
        per_state = []
        for state in states:
            totals = []
            for variant in self._variants(state):
                index = ComponentIndex()
                components = [index.components[key] for key in index.add(variant)]
                inputs = [[array if array is None or array.ndim == 1 else array[0]
                           for array in self._inputs([c], obs, turns)]
                          for c in components]
                starts = [procrustes_start(*arrays[:3], arrays[4]) for arrays in inputs]
                per_frame = np.empty(obs.num_frames)
                for t in range(obs.num_frames):
                    builder = GraphBuilder(noise, log_volume)
                    for component, (_, poses, seen, covariance, _), start in zip(components, inputs, starts):
                        if seen[t].any():
                            builder.add(component, poses[t], seen[t], None if covariance is None else covariance[t], start[t])
                    per_frame[t] = builder.evidence()
                totals.append(per_frame)
            per_state.append((np.stack(totals), {}))
        return LinearTerms.stack(per_state, LinearTerms.combination(self.symmetry)).scores({})

    # ----------------------------------------------------------------------- internals
    def _variants(self, state: AssemblyState) -> tuple[AssemblyState, ...]:
        if self.symmetry in ("representative", "turns"):
            return (state,)
        return state_variants(state)

    def _turns(self, model: AssemblyModel) -> Array | None:
        """(P, M, 4, 4) the parts' own turns under ``symmetry="turns"``, else None."""
        return model_turns(model) if self.symmetry == "turns" else None

    def _noise(self) -> GraphNoise:
        k = self.robust_k if self.robust_k is not None else ROBUST_DEFAULT_K.get(self.robust, 1.0)
        return GraphNoise(np.radians(self.sigma_rot_deg), self.sigma_trans_m, self.joints == "compliant",
                          np.radians(self.joint_sigma_rot_deg), self.joint_sigma_trans_m, self.robust, k)

    def _evaluate(self, index: ComponentIndex, obs: PoseObservations, backend: str, log_volume: float,
                  turns: Array | None) -> dict[ComponentKey, Array]:
        """(T,) log-evidence of every distinct component, components of one size in batches,
        with prior log-volume ``log_volume`` (observed frames turned to each by ``turns``, or not).

        A single observed part has evidence exactly ``-log V`` under any noise model (the
        optimum fits it exactly), so singletons skip the optimiser on either backend."""
        by_size: dict[int, list[tuple[ComponentKey, Component]]] = {}
        for key, component in index:
            by_size.setdefault(component.size, []).append((key, component))
        evidence = {}
        for size, members in by_size.items():
            if size == 1:
                for key, component in members:
                    evidence[key] = np.where(obs.observed[:, component.parts[0]], -log_volume, 0.0)
                continue
            step = max(1, _BATCH_ROWS // (obs.num_frames * size))
            for first in range(0, len(members), step):
                chunk = members[first:first + step]
                offsets, poses, seen, covariance, info = self._inputs([c for _, c in chunk], obs, turns)
                if backend == "fast":
                    values = rigid_component_evidence(offsets, poses, seen, info, log_volume)
                else:
                    starts = procrustes_start(offsets, poses, seen, info)
                    values = [component_evidence_over_frames(
                        component, poses[k], seen[k], None if covariance is None else covariance[k],
                        starts[k], self._noise(), log_volume) for k, (_, component) in enumerate(chunk)]
                evidence.update((key, v) for (key, _), v in zip(chunk, values))
        return evidence

    def _inputs(self, components: Sequence[Component], obs: PoseObservations,
                turns: Array | None) -> tuple[Array, Array, NDArray[np.bool_], Array | None, Array]:
        """Batched arrays of C same-size components (n parts) over T frames: offsets
        (C, 1, n, 4, 4), poses (C, T, n, 4, 4), observed (C, T, n), covariance (C, T, n, 6, 6)
        or None, info (6,); with ``turns`` (P, M, 4, 4), poses and covariances turned to fit
        each component (:func:`~factorasm.factors.turns.turn_to_hypothesis`)."""
        parts = np.array([c.parts for c in components])  # (C, n)
        offsets = np.stack([c.offsets for c in components])[:, None]
        poses = np.swapaxes(obs.poses[:, parts], 0, 1)
        seen = np.swapaxes(obs.observed[:, parts], 0, 1)
        covariance = None
        if self.use_covariance and obs.covariance is not None:
            covariance = np.swapaxes(obs.covariance[:, parts], 0, 1)
        info = information(np.radians(self.sigma_rot_deg), self.sigma_trans_m)
        if turns is not None and parts.shape[1] > 1:
            poses, choice = turn_to_hypothesis(offsets, poses, seen, turns[parts], info)
            if covariance is not None:
                covariance = turn_covariance(covariance, turns[parts], choice)
        return offsets, poses, seen, covariance, info


_BATCH_ROWS = 200_000
"""Largest (frame x component x part) batch gathered at once (about 0.4 GB of temporaries)."""
