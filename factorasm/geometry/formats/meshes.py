"""Part meshes: any format trimesh reads (OBJ, STL, PLY, GLB, ...), as one triangle mesh."""

from __future__ import annotations

from pathlib import Path

import trimesh


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Load a mesh file as a single ``trimesh.Trimesh`` (a multi-object file is concatenated).

    Units and axes are the file's own; the part model's contact frames must use the same.
    Raises ``FileNotFoundError`` naming the path when it does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no mesh file at {path}")
    return trimesh.load(path, force="mesh")
