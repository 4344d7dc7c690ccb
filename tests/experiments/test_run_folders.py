"""The one rule for output folders (fresh, overwrite, resume) and counts with their nouns."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from factorasm.experiments.run_folders import OUTPUT_MARKERS, OutputFolderError, claim_folder, holds_output
from factorasm.text import counted


def junk(folder):
    folder.mkdir(parents=True)
    (folder / "notes.txt").write_text("keep me")
    return folder


RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
SAVED = Path(__file__).resolve().parents[1] / "data" / "saved_before_move"
WRITTEN = {  # each marker's name: a file factorasm wrote (a record, a fixture) or the header it writes
    "config.json": RESULTS / "main_job" / "config.json",
    "apply.json": json.dumps({"data": "d", "versions": {"factorasm": "0.1.0", "numpy": "2"}}),
    "dataset.json": SAVED / "dataset" / "dataset.json",
    "pipeline.json": SAVED / "pipeline" / "pipeline.json",
    "chosen.json": RESULTS / "calibration_ikea_chair" / "chosen.json",
    "summary.csv": RESULTS / "main_job" / "summary.csv",
    "states.csv": "state,name,num_joints,num_components,joints\n0,empty,0,6,\n",
    "seeds.csv": RESULTS / "crossval_seeds" / "seeds.csv",
    "ablation.csv": RESULTS / "crossval_seeds" / "seed_0" / "ablation.csv",
}


def output(folder, marker="config.json"):
    """A folder holding ``marker`` (a glob: ``*`` taken as ``3``) as factorasm writes it, and another file."""
    folder.mkdir(parents=True)
    path = folder / marker.replace("*", "3")
    path.parent.mkdir(parents=True, exist_ok=True)
    written = WRITTEN[path.name]
    path.write_text(written.read_text() if isinstance(written, Path) else written)
    (folder / "other.csv").write_text("a,b\n")
    return folder


def test_a_missing_or_empty_folder_is_fresh_and_anything_else_is_refused_naming_the_remedies(tmp_path):
    assert claim_folder(tmp_path / "new") == tmp_path / "new" and not (tmp_path / "new").exists()
    (tmp_path / "empty").mkdir()
    assert claim_folder(tmp_path / "empty") == tmp_path / "empty" and (tmp_path / "empty").is_dir()
    claim_folder(tmp_path / "empty", absent=True)  # a writer that renames its folder into place
    assert not (tmp_path / "empty").exists()
    for folder in (junk(tmp_path / "junk"), output(tmp_path / "run")):
        with pytest.raises(OutputFolderError, match=r"already exists and is not empty; pass --overwrite to replace "
                                                    r"it, or choose another --out$"):
            claim_folder(folder)
        with pytest.raises(OutputFolderError, match=r"pass --overwrite to replace it, --resume to finish the run "
                                                    r"there, or choose another --save$"):
            claim_folder(folder, resume=False, option="--save")
    assert (tmp_path / "junk" / "notes.txt").read_text() == "keep me" and (tmp_path / "run" / "config.json").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputFolderError, match="is a file, not a folder"):
        claim_folder(tmp_path / "file", overwrite=True)


@pytest.mark.parametrize("marker", [m.pattern for m in OUTPUT_MARKERS])
def test_overwrite_replaces_a_folder_of_factorasm_output_only(tmp_path, marker):
    folder = output(tmp_path / "run", marker)
    assert holds_output(folder)
    assert claim_folder(folder, overwrite=True) == folder and not folder.exists()
    precious = junk(tmp_path / "precious")
    (precious / "configuration.json").write_text("{}")  # a near miss is not a marker
    name = precious / marker.replace("*", "3")  # nor is a file of the same name that factorasm did not write
    name.parent.mkdir(parents=True, exist_ok=True)
    name.write_text('{"title": "my thesis", "format": "latex"}' if name.suffix == ".json" else "chapter,page\n")
    assert not holds_output(precious)
    with pytest.raises(OutputFolderError, match="holds no factorasm results .*--overwrite replaces only"):
        claim_folder(precious, overwrite=True)
    assert (precious / "notes.txt").read_text() == "keep me"


def test_resume_keeps_a_run_and_refuses_what_holds_none_or_both_flags(tmp_path):
    run = output(tmp_path / "run")
    assert claim_folder(run, resume=True) == run and (run / "other.csv").exists()
    assert claim_folder(tmp_path / "new", resume=True) == tmp_path / "new"  # nothing to resume yet: a fresh start
    with pytest.raises(OutputFolderError, match="holds no factorasm results .*there is no run to resume"):
        claim_folder(junk(tmp_path / "junk"), resume=True)
    with pytest.raises(OutputFolderError, match="--overwrite replaces .* and --resume finishes .*: pass one of them"):
        claim_folder(run, overwrite=True, resume=True)
    assert (run / "config.json").exists()


def test_counts_take_the_plural_only_when_not_one():
    assert counted(1, "unlabelled video") == "1 unlabelled video"
    assert counted(0, "unlabelled video") == "0 unlabelled videos"
    assert counted(2, "class") == "2 classes" and counted(3, "box") == "3 boxes" and counted(2, "match") == "2 matches"
    assert counted(1, "fold") == "1 fold" and counted(18, "fold") == "18 folds"
    assert counted(2, "child", "children") == "2 children" and counted(1, "child", "children") == "1 child"


def test_an_interrupted_ablation_resumes_and_an_output_overlapping_its_input_is_refused(tmp_path):
    """An ablation over seeds writes only ``seed_N/ablation/CELL/config.json`` before its first
    table: it is a run to resume. And whatever the flags, ``--out`` may not overlap what is read."""
    ablation = output(tmp_path / "runs", "seed_*/ablation/*/config.json")
    assert claim_folder(ablation, resume=True) == ablation and (ablation / "seed_3").is_dir()
    data = output(tmp_path / "data", "dataset.json")
    for out in (data, data / "predictions", tmp_path):
        with pytest.raises(OutputFolderError, match=r"overlaps .*data, which this command reads"):
            claim_folder(out, overwrite=True, inputs=[data])
    assert (data / "dataset.json").is_file()
    assert claim_folder(tmp_path / "elsewhere", inputs=[data]) == tmp_path / "elsewhere"  # the control


def test_replace_later_checks_the_folder_and_leaves_it_for_its_writer(tmp_path):
    pipeline = output(tmp_path / "pipeline", "pipeline.json")
    assert claim_folder(pipeline, overwrite=True, replace_later=True) == pipeline
    assert (pipeline / "pipeline.json").exists()
    with pytest.raises(OutputFolderError, match="holds no factorasm results"):
        claim_folder(junk(tmp_path / "junk"), overwrite=True, replace_later=True)
