"""How far the blocks twin's joined bricks sit from the nominal poses, in millimetres and degrees.

For every video of the twin of ``--seed`` (its performances re-run from the video seeds
``(seed, video)``, exactly as :func:`~factorasm.twins.blocks.twin.simulate_duplo_blocks` makes
them, without rendering), at the end of the video (the finished target), for every pair of
joined bricks: the relative pose ``T_a^-1 T_b`` against two nominals,

- **the twin's own** (LDraw's lattice, 16.0 mm pitch): the clutch play alone;
- **the part model's** (``models/duplo_blocks.toml``, 15.9 mm pitch, the joint's pose): the
  error a factor that uses the model file faces (play and pitch).

Printed as JSON: per nominal, the quartiles and 95th percentile of the translation error (mm)
and of the rotation angle (degrees), and the standard deviation per axis of the translation
error in the lower brick's frame.

    python benchmarks/blocks_joint_spread.py [--seed 7] [--videos 145] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from factorasm.assembly import load_model
from factorasm.files import atomic_write
from factorasm.geometry.lie import so3_log
from factorasm.twins.blocks.bricks import BLOCKS_MODEL, HEIGHT_M, PITCH_M, model_lattice
from factorasm.twins.blocks.builder import BuildHabits, plan_build
from factorasm.twins.blocks.config import BlocksTwinConfig
from factorasm.twins.blocks.scene import perform
from factorasm.twins.blocks.targets import target_stacks
from factorasm.twins.blocks.twin import draw_targets


def joint_errors(seed: int, videos: int) -> dict[str, np.ndarray]:
    """(P, 3) translation errors (mm, lower brick's frame) and (P,) rotation angles (deg) of
    every joined pair at the end of each video, against the twin's and the model's nominal."""
    config = BlocksTwinConfig(videos=videos)
    model = load_model(BLOCKS_MODEL)
    stacks = target_stacks(model)
    habits = BuildHabits(config.error_rate, config.wrong_slot_share, config.disassembly_rate, config.level_bias,
                         config.under_weight, config.subassembly_rate, config.late_notice)
    pitch, height = model_lattice(model)
    out: dict[str, list] = {"twin_mm": [], "twin_deg": [], "model_mm": [], "model_deg": []}
    for k, target in enumerate(draw_targets(seed, videos)):
        rng = np.random.default_rng([seed, k])
        performance = perform(model, target, stacks[target], plan_build(model, stacks[target], habits, rng), config, rng)
        state = performance.changes[-1][1]
        frame = performance.poses(np.array([performance.duration - 0.1]))[0]
        for a, b in sorted({(j.part_a, j.part_b) for j in state.joints}):
            relative = np.linalg.inv(frame[model.part_names.index(a)]) @ frame[model.part_names.index(b)]
            nominal_model = state.relative_pose(a, b)
            nominal_twin = nominal_model.copy()
            nominal_twin[:3, 3] = np.round(nominal_model[:3, 3] / (pitch, pitch, height)) * (PITCH_M, PITCH_M, HEIGHT_M)
            for name, nominal in (("twin", nominal_twin), ("model", nominal_model)):
                out[f"{name}_mm"].append((relative[:3, 3] - nominal[:3, 3]) * 1e3)
                out[f"{name}_deg"].append(np.degrees(np.linalg.norm(so3_log(nominal[:3, :3].T @ relative[:3, :3]))))
    return {key: np.array(values) for key, values in out.items()}


def summary(errors: dict[str, np.ndarray]) -> dict[str, object]:
    result: dict[str, object] = {"joined_pairs": int(len(errors["twin_deg"]))}
    for name in ("twin", "model"):
        norm = np.linalg.norm(errors[f"{name}_mm"], axis=1)
        result[f"against_{name}_nominal"] = {
            "translation_mm_q25_q50_q75_q95": [round(float(q), 3) for q in np.percentile(norm, [25, 50, 75, 95])],
            "translation_mm_sd_xyz": [round(float(v), 3) for v in errors[f"{name}_mm"].std(axis=0)],
            "rotation_deg_q25_q50_q75_q95": [round(float(q), 3) for q in np.percentile(errors[f"{name}_deg"], [25, 50, 75, 95])]}
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=7, help="the twin's seed (default 7, a seed nobody reports)")
    parser.add_argument("--videos", type=int, default=BlocksTwinConfig().videos)
    parser.add_argument("--out", default=None, help="write the JSON here too")
    args = parser.parse_args()
    text = json.dumps({"seed": args.seed, "videos": args.videos, **summary(joint_errors(args.seed, args.videos))}, indent=1)
    print(text)
    if args.out:
        atomic_write(Path(args.out), text + "\n")


if __name__ == "__main__":
    main()
