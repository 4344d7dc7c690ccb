"""Every command that writes a folder follows the one rule: a folder of other files is refused,
naming --overwrite (and --resume where the command can finish a run), and --overwrite never
replaces it. (The rule itself: tests/experiments/test_run_folders.py.)"""

from __future__ import annotations

from pathlib import Path

import pytest

from factorasm.cli import main

SAVED = Path(__file__).resolve().parents[1] / "data" / "saved_before_move"
DATA = str(SAVED / "dataset")
SCORES = [str(SAVED / "scores"), "--scores", "log", "--methods", "argmax"]

COMMANDS = {  # name: (argv before the folder, the folder's option, whether the command resumes)
    "simulate ikea-chair": (["simulate", "ikea-chair", "--knob", "participants=1"], "--out", False),
    "simulate duplo-blocks": (["simulate", "duplo-blocks", "--small"], "--out", True),
    "crossval": (["crossval", "ikea_chair", "--data", DATA], "--out", True),
    "decode": (["decode", "ikea_chair", "--data", DATA, "--video", "p01_youtuber"], "--out", False),
    "fit": (["fit", "ikea_chair", "--data", DATA], "--out", False),
    "apply": (["apply", str(SAVED / "pipeline"), "--data", DATA], "--out", False),
    "segment": (["segment", *SCORES], "--out", True),
    "segment --save": (["segment", *SCORES], "--save", False),
    "segment --pipeline": (["segment", *SCORES[:3], "--pipeline", str(SAVED / "segmenter")], "--out", False),
    "calibrate": (["calibrate", "ikea-chair"], "--out", True),
    "train-imu": (["train-imu", DATA], "--out", True),
}


@pytest.mark.parametrize("command", COMMANDS)
def test_a_folder_of_other_files_is_refused_and_never_overwritten(command, tmp_path, capsys):
    argv, option, resumes = COMMANDS[command]
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("keep me")
    assert main([*argv, option, str(folder)]) == 2
    error = capsys.readouterr().err
    offer = "--overwrite to replace it, --resume to finish the run there" if resumes else "--overwrite to replace it, or"
    assert error.startswith("factorasm: error: ") and len(error.strip().splitlines()) == 1, error
    assert f"{folder} already exists and is not empty; pass {offer}" in error and f"choose another {option}" in error
    assert resumes or "--resume" not in error
    assert main([*argv, option, str(folder), "--overwrite"]) == 2
    assert f"{folder} holds no factorasm results" in capsys.readouterr().err
    assert [p.name for p in folder.iterdir()] == ["notes.txt"] and (folder / "notes.txt").read_text() == "keep me"
