"""The image scoring run on a small blocks twin: every keyframe scored for every candidate state,
one task per video with a failure kept apart, resume, and the VIDEO-only row with its pose errors
against the simulation's truth; the same for the pose-graph route, and the table of both."""

from __future__ import annotations

import json
import os
from dataclasses import replace

import numpy as np
import pytest

from factorasm.executors import Executor
from factorasm.experiments.image_assembly import ImagePlan, ImageRunError, image_rows, score_images
from factorasm.factors.image.scenes import ImageScoreSettings
from tests.conftest import sparse_blocks_twin

SETTINGS = ImageScoreSettings(refine_share=0.9)


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    return sparse_blocks_twin(tmp_path_factory.mktemp("image_run") / "twin", seed=5, videos=2)


def test_every_keyframe_is_scored_for_every_state_and_the_row_reads_the_scores(twin, tmp_path) -> None:
    out = tmp_path / "run"
    folder = score_images(ImagePlan(str(twin), SETTINGS), out, Executor())
    config = json.loads((out / "config.json").read_text())
    files = sorted(folder.glob("*.npz"))
    assert len(files) == 2
    for path in files:
        with np.load(path) as stored:
            assert stored["scores"].shape == (len(stored["segments"]), len(config["states"]))
            assert np.isfinite(stored["scores"]).all() and stored["scores"].std(axis=1).max() > 0
    summary = image_rows(twin, out)
    assert summary["videos"] == 2 and summary["visible_parts"] > 0
    assert summary["pose_error_mm"]["median"] < 3.0, summary["pose_error_mm"]  # the registration finds the bricks
    assert 0.0 <= summary["true_state_best"] <= 1.0 and len(summary["per_video_edit"]) == 2
    # resume keeps what is written
    stamp = os.stat(files[0]).st_mtime_ns
    score_images(ImagePlan(str(twin), SETTINGS), out, Executor(), resume=True)
    assert os.stat(files[0]).st_mtime_ns == stamp
    # another configuration is refused, not mixed in
    with pytest.raises(ImageRunError, match="another configuration"):
        score_images(ImagePlan(str(twin), replace(SETTINGS, refine_share=0.8)), out, Executor(), resume=True)


def test_the_pose_graph_route_detects_bricks_scores_every_state_and_fits_the_volume_per_fold(twin, tmp_path) -> None:
    from factorasm.experiments.pose_graph_route import PRIOR_VOLUMES_M3, DetectionPlan, detect_videos, pose_graph_rows

    out = tmp_path / "run"
    folder = detect_videos(DetectionPlan(str(twin), SETTINGS), out, Executor())
    config = json.loads((out / "pose_graph" / "config.json").read_text())
    assert config["pose_graph"]["symmetry"] == "turns"
    files = sorted(folder.glob("*.npz"))
    assert len(files) == 2
    for path in files:
        with np.load(path) as stored:
            assert stored["offset"].shape == stored["components"].shape == (len(stored["segments"]),
                                                                           len(config["states"]))
            assert stored["observed"].any() and np.isfinite(stored["offset"]).all()
            # a state's seen components: never more than the bricks seen at that keyframe
            assert (stored["components"] <= stored["observed"].sum(axis=1)[:, None]).all()
    summary = pose_graph_rows(twin, out)
    assert summary["videos"] == 2 and summary["detected_parts"] > 0
    # the detector finds the bricks: within half the stud pitch (a brick one stud off is 15.9 mm away)
    assert summary["pose_error_mm"]["median"] < 8.0, summary["pose_error_mm"]
    assert 0.0 <= summary["true_state_best_shared"] <= 1.0 and 0.0 <= summary["detected_share"] <= 1.0
    assert set(summary["prior_volume_m3_chosen"]) <= set(PRIOR_VOLUMES_M3)
    stamp = os.stat(files[0]).st_mtime_ns
    detect_videos(DetectionPlan(str(twin), SETTINGS), out, Executor(), resume=True)
    assert os.stat(files[0]).st_mtime_ns == stamp


def test_a_video_that_fails_is_reported_after_the_other_is_written(twin, tmp_path) -> None:
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(twin, broken)
    import cv2

    video = sorted(p for p in broken.iterdir() if (p / "keyframes.csv").is_file())[0]
    for frame in (video / "depth").iterdir():  # a sensor that read nothing
        cv2.imwrite(str(frame), np.zeros_like(cv2.imread(str(frame), cv2.IMREAD_UNCHANGED)))
    out = tmp_path / "run"
    with pytest.raises(ImageRunError, match=rf"1 video\(s\) failed, first {video.name}: .*video '{video.name}'"
                                            rf": the static mask needs at least one depth frame with the table in "
                                            rf"view.*--resume"):
        score_images(ImagePlan(str(broken), SETTINGS), out, Executor())
    assert [p.stem for p in (out / "image_scores").glob("*.npz")] != [] and \
        not (out / "image_scores" / f"{video.name}.npz").exists()


def test_the_image_benchmark_times_the_renderers_and_a_keyframe(twin) -> None:
    from benchmarks.image import bench_image

    figures = bench_image(data=twin, repeats=1)
    rates = figures["renders_per_s"]
    assert set(rates) == {"splat_240x320", "splat_120x160", "exact_240x320", "exact_120x160"}
    assert figures["splat_over_exact"]["240x320"] > 1  # the registration renderer is the faster one
    assert 0 < figures["registration_s"]["screened"] < figures["registration_s"]["refined"]
    assert figures["keyframe_s"]["keyframes"] >= 1 and figures["distinct_components"] >= 1
    route = figures["pose_graph_route_s"]
    assert route["detect_per_keyframe"] > 0 and route["score_per_keyframe"] > 0 and figures["route_ratio"] > 0


def test_the_image_assembly_command_scores_and_prints_the_row(twin, tmp_path, capsys) -> None:
    from factorasm.cli.main import main

    out = tmp_path / "cli"
    assert main(["image-assembly", str(twin), "--out", str(out), "--workers", "1", "--refine-share", "2",
                 "--route", "template", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((out / "summary.json").read_text()) and printed["videos"] == 2
    assert json.loads((out / "config.json").read_text())["settings"]["refine_share"] == 2
    for path in (out / "image_scores").glob("*.npz"):
        with np.load(path) as stored:
            assert not stored["refined"].any()  # a share above 1: nothing is refined
    # the folder rule: an existing run is not silently replaced, and the command resumes its own runs
    assert main(["image-assembly", str(twin), "--out", str(out), "--workers", "1"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["image-assembly", str(twin), "--out", str(out), "--workers", "1", "--refine-share", "2",
                 "--route", "template", "--resume", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["video_only_edit"] == printed["video_only_edit"]
    # --stream adds the stream's scores to the same run; the pose-graph route alone has none
    assert main(["image-assembly", str(twin), "--out", str(out), "--workers", "1", "--refine-share", "2",
                 "--route", "pose-graph", "--stream", "--resume"]) == 2
    assert "--route template or both" in capsys.readouterr().err
    assert main(["image-assembly", str(twin), "--out", str(out), "--workers", "1", "--refine-share", "2",
                 "--route", "template", "--stream", "--resume", "--json"]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in (out / "stream_scores").glob("*.npz")) == sorted(
        p.name for p in (out / "image_scores").glob("*.npz"))


def test_both_routes_print_and_the_comparison_table_holds_each(twin, tmp_path, capsys) -> None:
    from factorasm.cli.main import main

    out = tmp_path / "both"
    assert main(["image-assembly", str(twin), "--out", str(out), "--workers", "1", "--refine-share", "2"]) == 0
    printed = capsys.readouterr().out
    assert "template registration: VIDEO only" in printed and "pose graph: VIDEO only" in printed
    table = json.loads((out / "routes.json").read_text())
    assert set(table) == {"template_registration", "pose_graph"}
    for route, path in (("template_registration", out / "summary.json"), ("pose_graph", out / "pose_graph" /
                                                                          "summary.json")):
        assert table[route]["video_only_edit"] == json.loads(path.read_text())["video_only_edit"]


def test_the_route_refuses_a_pose_graph_factor_that_swaps_bricks_and_takes_its_own_without_one() -> None:
    import tomllib

    from factorasm.assembly.modelfile import model_from_dict, resolve_model_path
    from factorasm.errors import FactorConfigError
    from factorasm.experiments.pose_graph_route import ROUTE_FACTOR, route_factor

    raw = tomllib.loads(resolve_model_path("duplo_blocks").read_text())
    for symmetry in ("max", "representative"):
        raw["factors"]["pose_graph"]["symmetry"] = symmetry
        with pytest.raises(FactorConfigError, match=f"symmetry = 'turns'.*got '{symmetry}'"):
            route_factor(model_from_dict(raw))
    raw["factors"]["pose_graph"].update(symmetry="turns", robust="huber")
    assert route_factor(model_from_dict(raw)).robust == "huber"  # the model file's settings, not the route's
    del raw["factors"]["pose_graph"]
    assert route_factor(model_from_dict(raw)).robust == ROUTE_FACTOR["robust"]


def test_bad_detection_settings_are_typed_errors_naming_the_field() -> None:
    from factorasm.factors.image import ImageGeometryError
    from factorasm.factors.image.blocks import DetectionSettings
    from factorasm.factors.image.registration import SearchSettings

    for field, value in (("rounds", 0), ("h_m", 0.0), ("floor_deg", -1.0), ("min_pixels", 2.5)):
        with pytest.raises(ImageGeometryError, match=f"detection setting {field}"):
            DetectionSettings(**{field: value})
    with pytest.raises(ImageGeometryError, match="rest_heights_m"):
        SearchSettings(rest_heights_m=(0.0, -0.02))
    assert SearchSettings(rest_heights_m=(0,)).rest_height(0.003) == 0  # whole numbers are heights too
