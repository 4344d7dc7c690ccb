"""Experiments over several twin seeds: one run per seed and the two spreads."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from factorasm.cli import main
from factorasm.evaluation.seeds import per_video_metrics, seed_summary


def test_crossval_over_seeds_reports_spread_over_videos_and_over_seeds(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["crossval", "models/ikea_chair.toml", "--factor", "pairwise_translation", "--seeds", "1,2",
                 "--knob", "participants=1", "--workers", "1", "--no-plots", "--out", str(out),
                 "--cache", str(tmp_path / "cache")]) == 0
    assert "over seeds 1, 2" in capsys.readouterr().out
    runs = {seed: out / f"seed_{seed}" for seed in (1, 2)}
    videos = {seed: per_video_metrics(run)["assembly_accuracy"] for seed, run in runs.items()}
    summary = seed_summary(runs)["assembly_accuracy"]
    pooled = np.concatenate(list(videos.values()))
    assert summary["mean"] == pytest.approx(pooled.mean()) and summary["std_videos"] == pytest.approx(pooled.std())
    assert summary["std_seeds"] == pytest.approx(np.std([v.mean() for v in videos.values()], ddof=1))
    with (out / "seeds.csv").open() as handle:
        rows = list(csv.reader(handle))
    assert rows[1][:2] == ["pairwise_translation", "2"] and rows[1][2].startswith(f"{pooled.mean():.1f}+/-")
    assert main(["crossval", "models/ikea_chair.toml", "--seeds", "1,2", "--data", str(runs[1])]) == 2
    assert "--seeds draws synthetic twins" in capsys.readouterr().err
