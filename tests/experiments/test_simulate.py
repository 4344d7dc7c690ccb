"""``simulate`` as a function: a twin is written only into a fresh folder, or over factorasm output
when asked; the blocks twin also resumes. (The twins themselves: tests/twins.)"""

from __future__ import annotations

import json

import pytest

from factorasm.errors import FactorasmError
from factorasm.experiments import simulate
from factorasm.experiments.run_folders import OutputFolderError
from factorasm.experiments.simulate import simulate_twin, twin_config

ONE = {"participants": "1"}


def test_the_chair_twin_never_lands_in_another_twin_or_a_folder_of_other_files(tmp_path):
    twin = simulate_twin("ikea-chair", tmp_path / "twin", seed=0, knobs=ONE)
    assert twin.videos == 2 and twin.line() == f"wrote 2 videos of the ikea-chair twin to {twin.root} (seed 0)"
    manifest = (twin.root / "dataset.json").read_text()
    with pytest.raises(OutputFolderError, match=r"already exists and is not empty; pass --overwrite to replace it, "
                                                r"or choose another --out$"):
        simulate_twin("ikea-chair", twin.root, seed=1, knobs=ONE)  # another seed never silently replaces it
    assert (twin.root / "dataset.json").read_text() == manifest
    again = simulate_twin("ikea-chair", twin.root, seed=1, knobs=ONE, overwrite=True)
    assert json.loads((again.root / "dataset.json").read_text())["videos"] == ["p01_efficient", "p01_youtuber"]
    assert (again.root / "p01_efficient" / "labels.csv").read_text() != \
        (simulate_twin("ikea-chair", tmp_path / "seed0", seed=0, knobs=ONE).root / "p01_efficient" / "labels.csv").read_text()
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep me")
    with pytest.raises(OutputFolderError, match="holds no factorasm results"):
        simulate_twin("ikea-chair", precious, knobs=ONE, overwrite=True)
    assert (precious / "notes.txt").read_text() == "keep me"
    with pytest.raises(FactorasmError, match="--small, --workers and --resume are options of the duplo-blocks twin"):
        simulate_twin("ikea-chair", tmp_path / "x", resume=True)


def test_the_blocks_twin_claims_its_folder_before_the_simulator_runs_and_may_resume(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(simulate, "simulate_duplo_blocks",
                        lambda out, seed, config, workers, progress: calls.append((out, seed, workers)) or out)
    chair = simulate_twin("ikea-chair", tmp_path / "chair", knobs=ONE).root
    with pytest.raises(OutputFolderError, match="pass --overwrite to replace it, --resume to finish the run there"):
        simulate_twin("duplo-blocks", chair, small=True)  # the data loss, the other way round
    assert calls == [] and (chair / "p01_efficient").is_dir()
    with pytest.raises(OutputFolderError, match=r"holds no blocks twin to finish \(no truth/config.json\)"):
        simulate_twin("duplo-blocks", chair, seed=3, small=True, workers=1, resume=True)  # nor through --resume
    assert calls == [] and (chair / "dataset.json").is_file()
    stopped = tmp_path / "stopped"  # a blocks twin whose generation stopped: it resumes
    (stopped / "truth").mkdir(parents=True)
    (stopped / "truth" / "config.json").write_text('{"seed": 3}')
    (stopped / "dataset.json").write_text('{"format": "factorasm-dataset/1"}')
    done = simulate_twin("duplo-blocks", stopped, seed=3, small=True, workers=1, resume=True)
    assert calls == [(stopped, 3, 1)] and done.videos == 4 and done.line().startswith("wrote 4 videos of the duplo-blocks")
    with pytest.raises(FactorasmError, match="--workers must be >= 1, got 0"):
        simulate_twin("duplo-blocks", tmp_path / "b", workers=0)
    with pytest.raises(FactorasmError, match="no twin 'lego'; twins: ikea-chair, duplo-blocks"):
        simulate_twin("lego", tmp_path / "b")


def test_knobs_are_checked_by_name_and_the_small_blocks_twin_keeps_its_keyframed_share():
    assert twin_config("duplo-blocks", {"videos": "8"}, small=True).keyframed_videos == 4
    assert twin_config("duplo-blocks", {"videos": "8", "keyframed_videos": "1"}, small=True).keyframed_videos == 1
    with pytest.raises(FactorasmError, match="unknown twin knob 'dropuot'"):
        twin_config("ikea-chair", {"dropuot": "0.3"})
