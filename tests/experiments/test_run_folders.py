"""The one rule for output folders (fresh, overwrite, resume) and counts with their nouns."""

from __future__ import annotations

import pytest

from factorasm.experiments.run_folders import OUTPUT_MARKERS, OutputFolderError, claim_folder, holds_output
from factorasm.text import counted


def junk(folder):
    folder.mkdir(parents=True)
    (folder / "notes.txt").write_text("keep me")
    return folder


def output(folder, marker="config.json"):
    folder.mkdir(parents=True)
    (folder / marker).parent.mkdir(parents=True, exist_ok=True)
    (folder / marker).write_text("{}")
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


@pytest.mark.parametrize("marker", OUTPUT_MARKERS)
def test_overwrite_replaces_a_folder_of_factorasm_output_only(tmp_path, marker):
    marker = marker.replace("*", "3")
    folder = output(tmp_path / "run", marker)
    assert holds_output(folder)
    assert claim_folder(folder, overwrite=True) == folder and not folder.exists()
    precious = junk(tmp_path / "precious")
    (precious / "configuration.json").write_text("{}")  # a near miss is not a marker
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
