"""The twins' digests cover their folders: editing or adding any module of a twin's folder or of
``twins/common/`` changes its digest (so caches and the recorded calibration go stale), while a
module of the other twin's folder does not. Run on a copy of ``twins/`` in ``tmp_path``, the
cache module's folder constants pointed at it: the real files are never touched."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from factorasm.twins import cache


@pytest.fixture()
def copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the package's ``twins/`` folder (its ``.py`` files), which ``cache`` reads instead."""
    package = tmp_path / "factorasm"
    shutil.copytree(cache.TWINS, package / "twins", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(cache, "PACKAGE", package)
    monkeypatch.setattr(cache, "TWINS", package / "twins")
    return package / "twins"


def digests() -> tuple[str, str]:
    """The chair twin's digest (the one the calibration records) and the blocks twin's."""
    return cache.simulator_digest(), cache.sources_digest(cache.twin_sources(cache.BLOCKS_FOLDERS))


def test_the_copy_has_the_real_digests(copy: Path) -> None:
    copied = digests()
    with pytest.MonkeyPatch.context() as real:
        real.setattr(cache, "PACKAGE", Path(cache.__file__).parents[1])
        real.setattr(cache, "TWINS", Path(cache.__file__).parent)
        assert digests() == copied  # paths relative to the package, and bytes: the same


@pytest.mark.parametrize("folder", ["chair", "common"])
def test_editing_or_adding_a_module_of_the_chair_folders_changes_the_chair_digest(copy: Path, folder: str) -> None:
    chair, blocks = digests()
    module = sorted((copy / folder).glob("*.py"))[-1]
    original = module.read_text()
    module.write_text(original + "\n# an edit\n")
    edited = digests()
    assert edited[0] != chair
    assert (edited[1] != blocks) == (folder == "common")  # common/ is the blocks twin's too
    module.write_text(original)
    assert digests() == (chair, blocks)
    (copy / folder / "sub").mkdir()
    (copy / folder / "sub" / "added.py").write_text("VALUE = 1\n")  # a new module, one folder down
    assert digests()[0] != chair


def test_a_module_of_the_blocks_folder_leaves_the_chair_digest(copy: Path) -> None:
    """The control: the blocks twin's files change its digest, never the chair's."""
    chair, blocks = digests()
    (copy / "blocks" / "twin.py").write_text((copy / "blocks" / "twin.py").read_text() + "\n# an edit\n")
    (copy / "blocks" / "added.py").write_text("VALUE = 1\n")
    assert digests()[0] == chair and digests()[1] != blocks


def test_a_file_that_is_no_module_is_left_out(copy: Path) -> None:
    chair, _ = digests()
    (copy / "chair" / "notes.txt").write_text("not code\n")
    assert digests()[0] == chair
