"""The LDraw reader on small hand-written libraries (no shared data needed).

Expected coordinates are worked out by hand from the format: a type-1 line places a file by
``p -> A p + t``; 1 LDU = 0.4 mm; z-up coordinates are ``(x, z, -y)`` of LDraw's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from factorasm.errors import FactorasmError
from factorasm.geometry import is_rigid
from factorasm.geometry.formats.ldraw import (
    LDRAW_TO_ZUP,
    LDrawError,
    LDrawFormatError,
    LDrawMissingFileError,
    load_ldraw,
)

LDU = 0.0004


def _write(path: Path, *lines: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _normal(triangle: np.ndarray) -> np.ndarray:
    n = np.cross(triangle[1] - triangle[0], triangle[2] - triangle[0])
    return n / np.linalg.norm(n)


def test_axes_conversion_is_a_proper_rotation_to_z_up(tmp_path: Path) -> None:
    assert np.allclose(LDRAW_TO_ZUP @ LDRAW_TO_ZUP.T, np.eye(3))
    assert np.linalg.det(LDRAW_TO_ZUP) == pytest.approx(1.0)
    part = _write(tmp_path / "parts" / "t.dat", "0 a triangle", "3 16 1 -2 3 0 0 0 5 0 0")
    triangles = load_ldraw(part, [tmp_path]).triangles
    assert triangles.shape == (1, 3, 3) and triangles.dtype == np.float64
    # LDraw (1, -2, 3): 2 LDU *above* the origin (y points down) -> z = +2 LDU.
    np.testing.assert_allclose(triangles[0, 0], np.array([1.0, 3.0, 2.0]) * LDU)
    np.testing.assert_allclose(triangles[0, 2], np.array([5.0, 0.0, 0.0]) * LDU)


def test_quads_split_into_two_triangles_covering_the_quad(tmp_path: Path) -> None:
    part = _write(tmp_path / "parts" / "q.dat", "4 16 0 0 0 10 0 0 10 0 20 0 0 20")
    triangles = load_ldraw(part, [tmp_path]).triangles
    assert triangles.shape == (2, 3, 3)
    areas = [np.linalg.norm(np.cross(t[1] - t[0], t[2] - t[0])) / 2 for t in triangles]
    assert sum(areas) == pytest.approx(10 * 20 * LDU**2)
    corners = {tuple(np.round(v / LDU, 9)) for v in triangles.reshape(-1, 3)}
    assert corners == {(0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (10.0, 20.0, 0.0), (0.0, 20.0, 0.0)}


def test_references_resolve_case_insensitively_and_transforms_compose(tmp_path: Path) -> None:
    # top -> S\Sub.DAT (stored as parts/s/sub.dat), rotated 90 deg about LDraw y and moved by
    # (10, 0, 0); sub -> prim.dat (in p/), scaled by 2 and moved by (0, -5, 0).
    top = _write(tmp_path / "parts" / "top.dat", "1 16 10 0 0 0 0 1 0 1 0 -1 0 0 S\\Sub.DAT")
    _write(tmp_path / "parts" / "s" / "sub.dat", "1 16 0 -5 0 2 0 0 0 2 0 0 0 2 PRIM.dat")
    _write(tmp_path / "p" / "Prim.dat", "3 16 1 0 0 0 0 1 0 0 0")
    triangles = load_ldraw(top, [tmp_path]).triangles
    assert triangles.shape == (1, 3, 3)
    # (1, 0, 0) -> sub: (2, -5, 0) -> top: A (2, -5, 0) + t = (0, -5, -2) + (10, 0, 0) = (10, -5, -2)
    # -> z-up (x, z, -y) = (10, -2, 5).
    np.testing.assert_allclose(triangles[0, 0], np.array([10.0, -2.0, 5.0]) * LDU)
    # (0, 0, 1) -> (0, -5, 2) -> (2, -5, 0) + (10, 0, 0) = (12, -5, 0) -> z-up (12, 0, 5).
    np.testing.assert_allclose(triangles[0, 1], np.array([12.0, 0.0, 5.0]) * LDU)


def test_stud_placements_are_recorded_through_groups(tmp_path: Path) -> None:
    _write(tmp_path / "p" / "stud.dat", "3 16 0 0 0 1 0 0 0 -1 0")
    _write(
        tmp_path / "p" / "stug-1x2.dat",
        "1 16 -10 0 0 1 0 0 0 1 0 0 0 1 stud.dat",
        "1 16 10 0 0 1 0 0 0 1 0 0 0 1 stud.dat",
    )
    part = _write(
        tmp_path / "parts" / "brick.dat",
        "4 16 -20 0 -10 20 0 -10 20 0 10 -20 0 10",
        "1 16 0 -24 0 1 0 0 0 3 0 0 0 1 stug-1x2.dat",  # two studs 24 LDU up, 3x taller
        "1 16 0 4 0 1 0 0 0 -10 0 0 0 1 stud.dat",  # mirrored: a tube pointing down
    )
    geometry = load_ldraw(part, [tmp_path])
    assert [s.file for s in geometry.studs] == ["stud.dat"] * 3  # the group itself is no stud
    up = geometry.studs[:2]
    np.testing.assert_allclose(sorted(s.pose[0, 3] for s in up), [-10 * LDU, 10 * LDU])
    for stud in up:
        assert stud.pose[2, 3] == pytest.approx(24 * LDU)
        np.testing.assert_allclose(stud.pose[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
        assert stud.matrix[2, 2] == pytest.approx(3.0)  # the scale stays in the affine matrix
        assert is_rigid(stud.pose)
    tube = geometry.studs[2]
    assert is_rigid(tube.pose) and tube.pose[2, 2] == pytest.approx(-1.0)
    assert tube.pose[2, 3] == pytest.approx(-4 * LDU)
    assert tube.source == "brick.dat:3"
    assert len(geometry.triangles) == 2 + 3
    without = load_ldraw(part, [tmp_path], expand_studs=False)
    assert len(without.triangles) == 2 and len(without.studs) == 3


def test_bfc_winding_follows_invertnext_and_mirroring(tmp_path: Path) -> None:
    # A certified triangle; placed as written, LDraw (0,0,0),(1,0,0),(0,0,-1) becomes z-up
    # (0,0,0),(1,0,0),(0,-1,0), whose right-hand normal is -z.
    _write(tmp_path / "p" / "tri.dat", "0 BFC CERTIFY CCW", "3 16 0 0 0 1 0 0 0 0 -1")
    identity = "1 16 0 0 0 1 0 0 0 1 0 0 0 1 tri.dat"
    mirror_x = "1 16 0 0 0 -1 0 0 0 1 0 0 0 1 tri.dat"
    part = _write(
        tmp_path / "parts" / "w.dat",
        "0 BFC CERTIFY CCW",
        identity,
        "0 BFC INVERTNEXT",
        identity,
        mirror_x,
        "0 BFC INVERTNEXT",
        mirror_x,
    )
    normals = [_normal(t) for t in load_ldraw(part, [tmp_path]).triangles]
    np.testing.assert_allclose(normals[0], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(normals[1], [0.0, 0.0, 1.0], atol=1e-12)  # inverted on request
    np.testing.assert_allclose(normals[2], [0.0, 0.0, -1.0], atol=1e-12)  # mirror keeps the side
    np.testing.assert_allclose(normals[3], [0.0, 0.0, 1.0], atol=1e-12)


def test_cw_files_are_returned_counter_clockwise(tmp_path: Path) -> None:
    ccw = _write(tmp_path / "parts" / "ccw.dat", "0 BFC CERTIFY CCW", "3 16 0 0 0 1 0 0 0 0 -1")
    cw = _write(tmp_path / "parts" / "cw.dat", "0 BFC CERTIFY CW", "3 16 0 0 -1 1 0 0 0 0 0")
    # The same triangle written in the opposite order, declared clockwise.
    n_ccw = _normal(load_ldraw(ccw, [tmp_path]).triangles[0])
    n_cw = _normal(load_ldraw(cw, [tmp_path]).triangles[0])
    np.testing.assert_allclose(n_cw, n_ccw, atol=1e-12)


@pytest.mark.parametrize(
    ("line", "fragment"),
    [
        ("3 16 1 2 3 4 5 6", "type 3 line needs a colour and 9 numbers"),
        ("4 16 0 0 0 1 0 0 1 one 0 0 1 0", "expected a number, got 'one'"),
        ("3 16 0 0 0 1 0 0 nan 1 0", "finite"),
        ("1 16 0 0 0 1 0 0 0 1 0 0 0 1", "type 1 line needs"),
        ("7 16 0 0 0", "unknown line type '7'"),
        ("3 red 0 0 0 1 0 0 0 1 0", "colour"),
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path: Path, line: str, fragment: str) -> None:
    part = _write(tmp_path / "parts" / "bad.dat", "0 header", "", line)
    with pytest.raises(LDrawFormatError) as caught:
        load_ldraw(part, [tmp_path])
    message = str(caught.value)
    assert "bad.dat, line 3" in message and fragment in message
    assert caught.value.line == 3 and isinstance(caught.value, FactorasmError)


def test_malformed_line_in_a_subfile_names_the_subfile(tmp_path: Path) -> None:
    part = _write(tmp_path / "parts" / "top.dat", "1 16 0 0 0 1 0 0 0 1 0 0 0 1 s\\sub.dat")
    _write(tmp_path / "parts" / "s" / "sub.dat", "0 ok", "4 16 0 0 0")
    with pytest.raises(LDrawFormatError, match=r"sub\.dat, line 2"):
        load_ldraw(part, [tmp_path])


def test_missing_reference_names_the_missing_file(tmp_path: Path) -> None:
    part = _write(tmp_path / "parts" / "top.dat", "0 x", "1 16 0 0 0 1 0 0 0 1 0 0 0 1 s\\nowhere.dat")
    with pytest.raises(LDrawMissingFileError) as caught:
        load_ldraw(part, [tmp_path])
    assert caught.value.name == "s\\nowhere.dat" and caught.value.line == 2
    assert "nowhere.dat" in str(caught.value) and "top.dat, line 2" in str(caught.value)
    with pytest.raises(LDrawMissingFileError, match="absent.dat"):
        load_ldraw(tmp_path / "absent.dat", [tmp_path])


def test_reference_cycles_are_refused(tmp_path: Path) -> None:
    part = _write(tmp_path / "parts" / "a.dat", "1 16 0 0 0 1 0 0 0 1 0 0 0 1 b.dat")
    _write(tmp_path / "parts" / "b.dat", "1 16 0 0 0 1 0 0 0 1 0 0 0 1 A.DAT")
    with pytest.raises(LDrawError, match="cycle"):
        load_ldraw(part, [tmp_path])


def test_library_root_defaults_to_the_folder_above_parts(tmp_path: Path) -> None:
    part = _write(tmp_path / "lib" / "parts" / "top.dat", "1 16 0 0 0 1 0 0 0 1 0 0 0 1 prim.dat")
    _write(tmp_path / "lib" / "p" / "prim.dat", "3 16 0 0 0 1 0 0 0 1 0")
    assert load_ldraw(part).triangles.shape == (1, 3, 3)
