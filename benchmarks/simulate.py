"""``factorasm bench simulate``: time and disk of the DUPLO blocks twin, per video and in all.

Generates the twin (the defaults, or ``videos`` of them; ``knobs`` as ``--knob`` does) into a
scratch folder with ``workers`` processes and reports the wall time, the core-seconds per
video (wall x workers / videos), the disk use by kind of file (RGB PNGs, depth PNGs, IMU tables,
the rest) in all and per video, the stored frames per video, and the twin's statistics beside
the paper's (:mod:`factorasm.twins.blocks.statistics`). Then, side by side in this
process on one scene of the twin, the renderer's costs: a shaded render, a three-sub-frame
motion-blurred render with the sensor model, and an instance count (best and median of
``repeats``). Targets (issue 14): the default twin in under 10 minutes on a 2-core machine, at
most about 2 GB.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.timing import interleaved
from factorasm.twins.blocks.config import BlocksTwinConfig
from factorasm.twins.blocks.statistics import blocks_statistics
from factorasm.twins.blocks.twin import SceneTrack, simulate_duplo_blocks, simulate_video
from factorasm.twins.blocks.rgbd import RGBDCamera, SceneRenderer
from factorasm.twins.blocks.structured_light import SensorEffects, sense

KINDS = {"rgb_png": "rgb", "depth_png": "depth", "imu_csv": "imu_"}


def bench_simulate(seed: int = 0, videos: int | None = None, workers: int = 2, repeats: int = 3,
                   knobs: dict[str, str] | None = None) -> dict[str, object]:
    """The figures of the module docstring as one JSON-ready dict."""
    defaults = BlocksTwinConfig()
    settings = dict(knobs or {})
    if videos is not None:
        settings |= {"videos": str(videos),
                     "keyframed_videos": str(round(videos * defaults.keyframed_videos / defaults.videos))}
    config = BlocksTwinConfig.with_knobs(settings)
    result: dict[str, object] = {"benchmark": "simulate", "seed": seed, "videos": int(config.videos), "workers": workers}
    with tempfile.TemporaryDirectory() as scratch:
        start = time.perf_counter()
        root = simulate_duplo_blocks(Path(scratch) / "twin", seed, config, workers=workers)
        wall = time.perf_counter() - start
        result["wall_s"] = round(wall, 1)
        result["core_s_per_video"] = round(wall * workers / config.videos, 2)
        sizes = _sizes(root)
        result |= {f"{kind}_mb": round(size / 1e6, 1) for kind, size in sizes.items()}
        result["total_mb_per_video"] = round(sum(sizes.values()) / 1e6 / config.videos, 2)
        result["stored_frames_per_video"] = round(len(list(root.glob("*/rgb/*.png"))) / config.videos, 1)
        result["statistics"] = blocks_statistics(root)
    result |= _renderer_costs(seed, repeats)
    result["targets"] = {"wall_s_default_twin_2_cores": 600, "total_mb_default_twin": 2000}
    return result


def _sizes(root: Path) -> dict[str, int]:
    """Bytes per kind of file under ``root``."""
    sizes = dict.fromkeys([*KINDS, "other"], 0)
    for path in root.rglob("*"):
        if not path.is_file():
            continue
        kind = next((k for k, marker in KINDS.items() if (marker in path.parent.name if k != "imu_csv"
                                                           else path.name.startswith(marker))), "other")
        sizes[kind] += path.stat().st_size
    return sizes


def _renderer_costs(seed: int, repeats: int) -> dict[str, object]:
    """Milliseconds per call on a mid-video scene of one simulated video (best, median)."""
    with SceneRenderer(RGBDCamera()) as renderer:
        video = simulate_video("v000", "wall", np.random.default_rng([seed, 999]), BlocksTwinConfig(), False, renderer)
        t = float(np.median(video.capture))
        track = SceneTrack(video.performance, np.array([t - 1 / 90, t, t + 1 / 90]), {
            p: video.performance.model.part_colors[p] for p in video.performance.model.part_names})
        scenes = [track.scene(i) for i in range(3)]
        rng = np.random.default_rng(seed)
        timings, _ = interleaved({
            "render_ms": lambda: renderer.render(scenes[1]),
            "blurred_render_and_sense_ms": lambda: sense(renderer.render_blurred(scenes), renderer.camera,
                                                         SensorEffects(), rng),
            "instance_count_ms": lambda: renderer.instance_counts(scenes[1]),
        }, repeats)
    return {name: {"best": round(1000 * t.best, 2), "median": round(1000 * t.median, 2)} for name, t in timings.items()}
