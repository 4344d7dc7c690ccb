"""The DUPLO part model (models/duplo.toml) against the LDraw parts library's real geometry.

Reference numbers are the DUPLO dimensions the model states: stud pitch 15.9 mm, body height
19.2 mm, so a 2x2 brick is 31.8 x 31.8 mm in plan and a 2x4 brick 63.6 x 31.8 mm. LDraw data:
../shared/data/ldraw-duplo (bricks 3437 = 2x2, 3011 = 2x4); skipped when absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from factorasm.assembly import load_model
from factorasm.geometry import rot_z
from factorasm.geometry.formats.ldraw import LDrawGeometry, load_ldraw
from tests.conftest import ROOT, SHARED

pytestmark = pytest.mark.shared

LIBRARY = SHARED / "data" / "ldraw-duplo"

MM = 1e-3
BRICKS = {  # LDraw part -> (model type, footprint in mm (long, short), number of top studs)
    "3437": ("brick_2x2", (31.8, 31.8), 4),
    "3011": ("brick_2x4", (63.6, 31.8), 8),
}
BODY_HEIGHT = 19.2 * MM
POSITION_TOL = 1.0 * MM
HEIGHT_TOL = 0.5 * MM


def _library() -> Path:
    if not LIBRARY.is_dir():
        pytest.skip(f"{LIBRARY} is absent (tests on real data need ../shared)")
    return LIBRARY


_CACHE: dict[tuple[str, bool], LDrawGeometry] = {}


def _brick(part: str, expand_studs: bool = True) -> LDrawGeometry:
    key = (part, expand_studs)
    if key not in _CACHE:
        library = _library()
        _CACHE[key] = load_ldraw(library / "parts" / f"{part}.dat", [library], expand_studs=expand_studs)
    return _CACHE[key]


def _bottom_centre(geometry: LDrawGeometry) -> np.ndarray:
    """Centre of the bottom face of the triangles' bounding box: the model's brick origin."""
    low, high = geometry.bounds
    return np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]])


def _top_studs(geometry: LDrawGeometry) -> list[np.ndarray]:
    """Positions (brick frame, metres) of the stud placements whose axis points up."""
    origin = _bottom_centre(geometry)
    return [s.pose[:3, 3] - origin for s in geometry.studs if s.pose[2, 2] > 0.9]


def _same_points(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """Whether two (n, 2) point sets coincide one to one within ``tol``."""
    if a.shape != b.shape:
        return False
    distances = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    nearest = distances.argmin(axis=1)
    return len(set(nearest.tolist())) == len(a) and bool(np.all(distances.min(axis=1) <= tol))


def test_reader_flattens_the_whole_part() -> None:
    # SOURCE.md of the data set states 572 and 1,180 triangles (quads split in two).
    assert _brick("3437").triangles.shape == (572, 3, 3)
    assert _brick("3011").triangles.shape == (1180, 3, 3)
    assert np.all(np.isfinite(_brick("3011").triangles))


@pytest.mark.parametrize("part", sorted(BRICKS))
def test_stud_primitives_are_duplo_studs_on_top_and_tubes_below(part: str) -> None:
    geometry = _brick(part)
    _, _, count = BRICKS[part]
    top = [s for s in geometry.studs if s.pose[2, 2] > 0.9]
    below = [s for s in geometry.studs if s.pose[2, 2] < -0.9]
    assert len(top) == count
    assert {s.file for s in top} == {"stud7.dat"}  # "Stud Duplo Open"
    assert below and {s.file for s in below} == {"stud8.dat"}  # "Stud Duplo Tube", inside
    low, high = geometry.bounds
    for stud in below:
        assert np.all(stud.pose[:3, 3] > low) and np.all(stud.pose[:3, 3] < high)


@pytest.mark.parametrize("part", sorted(BRICKS))
def test_stud_positions_match_the_model(part: str) -> None:
    type_name, _, _ = BRICKS[part]
    part_type = load_model(ROOT / "models" / "duplo.toml").part_types[type_name]
    model = np.array([c.pose[:3, 3] for c in part_type.contacts if c.kind == "stud"])
    ldraw = np.array(_top_studs(_brick(part)))
    assert len(ldraw) == len(model)
    # LDraw's long axis may be either horizontal axis: accept the model up to a quarter turn.
    matches = [
        turn for turn in (0, 90)
        if _same_points((ldraw @ rot_z(np.radians(turn))[:3, :3].T)[:, :2], model[:, :2], POSITION_TOL)
    ]
    assert matches, f"LDraw studs {np.round(ldraw[:, :2] / MM, 2).tolist()} mm match no turn of the model's"
    # Every stud base lies on the top face of the body, at the model's stud height.
    np.testing.assert_allclose(ldraw[:, 2], model[:, 2], atol=HEIGHT_TOL)


@pytest.mark.parametrize("part", sorted(BRICKS))
def test_body_height_and_footprint(part: str) -> None:
    _, (long_side, short_side), _ = BRICKS[part]
    body = _brick(part, expand_studs=False)
    low, high = body.bounds
    assert high[2] - low[2] == pytest.approx(BODY_HEIGHT, abs=HEIGHT_TOL)
    plan = sorted(high[:2] - low[:2], reverse=True)
    assert plan[0] == pytest.approx(long_side * MM, abs=POSITION_TOL)
    assert plan[1] == pytest.approx(short_side * MM, abs=POSITION_TOL)
    # The studs stand on the body: with them, the part is taller, and no wider.
    full_low, full_high = _brick(part).bounds
    assert full_high[2] > high[2] + 1 * MM
    np.testing.assert_allclose(full_low, low, atol=1e-9)
    np.testing.assert_allclose(full_high[:2], high[:2], atol=1e-9)


@pytest.mark.parametrize("part", sorted(BRICKS))
def test_faces_on_the_bounding_box_point_outwards(part: str) -> None:
    """BFC winding, through mirroring references (box3u2p) and INVERTNEXT (the inner box)."""
    geometry = _brick(part)
    triangles = geometry.triangles
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    low, high = geometry.bounds
    for axis in range(3):
        for sign, value in ((-1.0, low[axis]), (1.0, high[axis])):
            on_face = np.all(np.abs(triangles[:, :, axis] - value) < 1e-9, axis=1)
            assert on_face.any()
            assert np.all(np.sign(normals[on_face, axis]) == sign), (axis, sign)
    # The ceiling of the hollow inside (4 LDU below the top face) faces down, into the cavity.
    top_of_body = _bottom_centre(geometry)[2] + BODY_HEIGHT
    ceiling = np.all(np.abs(triangles[:, :, 2] - (top_of_body - 1.6 * MM)) < 1e-6, axis=1)
    assert ceiling.any() and np.all(normals[ceiling, 2] < 0)


def test_the_papers_block_set_is_a_2x2_and_a_2x4_brick_in_four_colours() -> None:
    blocks = load_model(ROOT / "models" / "duplo_blocks.toml")
    small = load_model(ROOT / "models" / "duplo.toml")
    assert len(blocks.part_names) == 8
    ldraw_colours = {"red": "#C91A09", "blue": "#0055BF", "green": "#237841", "yellow": "#F2CD37"}
    for colour, code in ldraw_colours.items():
        rgb = tuple(int(code[k:k + 2], 16) / 255 for k in (1, 3, 5))
        assert blocks.part_type_of[f"{colour}_2x2"] == "brick_2x2" and blocks.part_type_of[f"{colour}_2x4"] == "brick_2x4"
        assert blocks.part_colors[f"{colour}_2x2"] == blocks.part_colors[f"{colour}_2x4"] == rgb
    # the same brick geometry as the small model (checked against LDraw above), contact by contact
    for name, part_type in small.part_types.items():
        mine = blocks.part_types[name]
        assert [c.name for c in mine.contacts] == [c.name for c in part_type.contacts]
        for a, b in zip(mine.contacts, part_type.contacts):
            np.testing.assert_array_equal(a.pose, b.pose)

