"""Part meshes in model files: real OBJ files (../shared/data/ikea-stefan) load through the
model-file loader and trimesh; a missing mesh is a ModelFileError naming the key."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from factorasm.assembly import load_model
from factorasm.errors import ModelFileError
from factorasm.geometry.formats.meshes import load_mesh
from tests.conftest import SHARED

STEFAN = SHARED / "data" / "ikea-stefan"
MESHES = [f"{i:02d}.obj" for i in range(6)]


def _stefan() -> Path:
    if not STEFAN.is_dir():
        pytest.skip(f"{STEFAN} is absent (tests on real data need ../shared)")
    return STEFAN


def _model_file(folder: Path, mesh: str) -> Path:
    path = folder / "one_part.toml"
    path.write_text(
        'name = "one_part"\n'
        "[parts]\n"
        'p = "panel"\n'
        "[part_types.panel]\n"
        f"mesh = {mesh!r}\n"  # a TOML literal string: no escapes in the path
        "[part_types.panel.contacts.c]\n"
        'kind = "hole"\n'
        "position = [0.0, 0.0, 0.0]\n"
        "normal = [0, 0, 1]\n"
        "x_axis = [1, 0, 0]\n"
    )
    return path


def _obj_counts(path: Path) -> tuple[np.ndarray, int]:
    """Vertex positions and triangle count (an n-gon is n - 2 triangles) read from the text."""
    positions, triangles = [], 0
    for line in path.read_text().splitlines():
        words = line.split()
        if words[:1] == ["v"]:
            positions.append([float(w) for w in words[1:4]])
        elif words[:1] == ["f"]:
            triangles += len(words) - 3
    return np.array(positions), triangles


@pytest.mark.shared
@pytest.mark.parametrize("name", MESHES)
def test_real_obj_meshes_load_through_a_model_file(tmp_path: Path, name: str) -> None:
    obj = _stefan() / name
    model = load_model(_model_file(tmp_path, str(obj)))
    part_type = model.part_types["panel"]
    assert part_type.mesh is not None and Path(part_type.mesh) == obj.resolve()
    mesh = load_mesh(part_type.mesh)
    positions, triangles = _obj_counts(obj)
    # A closed solid has at least a box's 8 corners and 12 triangles.
    assert len(mesh.vertices) >= 8 and len(mesh.faces) >= 12
    assert len(mesh.faces) == triangles
    bounds = mesh.bounds
    assert np.all(np.isfinite(bounds)) and np.all(bounds[1] - bounds[0] > 0)
    np.testing.assert_allclose(bounds, [positions.min(axis=0), positions.max(axis=0)], atol=1e-9)


@pytest.mark.shared
def test_mesh_path_is_relative_to_the_model_file(tmp_path: Path) -> None:
    obj = _stefan() / "01.obj"
    relative = os.path.relpath(obj, tmp_path)
    assert not Path(relative).is_absolute()
    model = load_model(_model_file(tmp_path, relative))
    assert Path(model.part_types["panel"].mesh) == obj.resolve()


def test_missing_mesh_names_the_key(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError) as caught:
        load_model(_model_file(tmp_path, "no_such_mesh.obj"))
    assert caught.value.key == "part_types.panel.mesh"
    assert "part_types.panel.mesh" in str(caught.value) and "no_such_mesh.obj" in str(caught.value)
