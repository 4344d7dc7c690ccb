"""Model files: every malformed model raises ModelFileError naming the file and the dotted key.

Each bad model is the valid ``BASE`` model below with one small edit (see :func:`variant`), so a
test fails for exactly the problem it names.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from factorasm.assembly import load_model
from factorasm.errors import FactorasmError, ModelFileError

ROOT = Path(__file__).resolve().parents[2]

# Two part types with geometric contacts: a block with a hole at each end (+-x), a socket on top
# (on the z axis), two studs from a contact grid, and a half-turn symmetry about z; and a peg with
# an end at each side. Two mating rules; the top socket allows twists 0 and 180 because the
# block's half turn twists it by 180 degrees.
BASE = """\
name = "pegs"
description = "two blocks joined by a peg"

[parts]
block_1 = "block"
block_2 = "block"
peg_1 = "peg"

[part_types.block.contacts]
hole_1 = { kind = "hole", position = [-0.05, 0.0, 0.0], normal = [-1, 0, 0], x_axis = [0, 0, 1] }
hole_2 = { kind = "hole", position = [0.05, 0.0, 0.0], normal = [1, 0, 0], x_axis = [0, 0, 1] }
top = { kind = "socket", position = [0.0, 0.0, 0.01], normal = [0, 0, 1], x_axis = [1, 0, 0] }

[[part_types.block.contact_grids]]
prefix = "stud"
kind = "stud"
counts = [2, 1]
pitch = 0.02
center = [0.0, 0.0, -0.01]
normal = [0, 0, -1]
x_axis = [1, 0, 0]

[[part_types.block.symmetries]]
name = "half_turn"
axis = [0, 0, 1]
angle_deg = 180

[part_types.peg.contacts]
end_1 = { kind = "peg_end", position = [0.0, 0.0, 0.02], normal = [0, 0, 1], x_axis = [1, 0, 0] }
end_2 = { kind = "peg_end", position = [0.0, 0.0, -0.02], normal = [0, 0, -1], x_axis = [1, 0, 0] }

[[mating]]
kinds = ["hole", "peg_end"]

[[mating]]
kinds = ["socket", "peg_end"]
twists_deg = [0, 180]
engage_all = false
"""

HOLE_1 = 'hole_1 = { kind = "hole", position = [-0.05, 0.0, 0.0], normal = [-1, 0, 0], x_axis = [0, 0, 1] }'
HOLE_2 = 'hole_2 = { kind = "hole", position = [0.05, 0.0, 0.0], normal = [1, 0, 0], x_axis = [0, 0, 1] }'
SYMMETRY = '[[part_types.block.symmetries]]\nname = "half_turn"\naxis = [0, 0, 1]\nangle_deg = 180\n'
GRID_COUNTS = "counts = [2, 1]"
RULE_1 = '[[mating]]\nkinds = ["hole", "peg_end"]\n'
RULE_2_TWISTS = "twists_deg = [0, 180]"


def variant(*edits: tuple[str, str]) -> str:
    """``BASE`` with each ``(old, new)`` replacement applied exactly once."""
    text = BASE
    for old, new in edits:
        assert text.count(old) == 1, f"edit anchor not found exactly once: {old!r}"
        text = text.replace(old, new)
    return text


def write(tmp_path: Path, text: str, name: str = "model.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(tmp_path: Path, text: str) -> tuple[ModelFileError, Path]:
    """Load ``text`` as a model file; return the ModelFileError it must raise, and the path."""
    path = write(tmp_path, text)
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    return info.value, path


def assert_names(error: ModelFileError, path: Path, key: str, *fragments: str) -> None:
    """The error's key is ``key`` and its message names the path, the key and every fragment."""
    assert isinstance(error, FactorasmError) and isinstance(error, ValueError)
    assert error.key == key
    assert Path(error.path) == path
    message = str(error)
    assert str(path) in message
    assert f"'{key}'" in message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


# --------------------------------------------------------------------------- valid models


def test_base_model_loads(tmp_path: Path) -> None:
    model = load_model(write(tmp_path, BASE))
    assert model.name == "pegs"
    assert model.description == "two blocks joined by a peg"
    assert model.part_names == ("block_1", "block_2", "peg_1")
    block = model.type_of("block_1")
    assert block.contact_names == ("hole_1", "hole_2", "top", "stud_1", "stud_2")
    assert [c.kind for c in block.contacts] == ["hole", "hole", "socket", "stud", "stud"]
    assert len(block.group) == 2
    assert model.has_geometry
    assert model.rule_for("peg_end", "hole").twists_deg == (0,)
    assert model.rule_for("socket", "peg_end").twists_deg == (0, 180)
    assert model.rule_for("stud", "peg_end") is None
    # Grid contacts sit at center +- pitch/2 along x_axis, with the grid's normal.
    stud_1, stud_2 = block.contact("stud_1").pose, block.contact("stud_2").pose
    np.testing.assert_allclose(stud_1[:3, 3], [-0.01, 0.0, -0.01], atol=1e-12)
    np.testing.assert_allclose(stud_2[:3, 3], [0.01, 0.0, -0.01], atol=1e-12)
    np.testing.assert_allclose(stud_1[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    # The half turn swaps the holes and twists the top socket by 180 degrees.
    half_turn = next(e for e in block.group if not e.is_identity)
    index = block.contact_index
    assert half_turn.permutation[index["hole_1"]] == index["hole_2"]
    assert half_turn.permutation[index["top"]] == index["top"]
    assert half_turn.twist_offsets_deg[index["top"]] == 180
    assert half_turn.permutation[index["stud_1"]] == index["stud_2"]


def test_base_model_with_existing_mesh_loads(tmp_path: Path) -> None:
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "block.obj").write_text("v 0 0 0\n")
    text = variant(("[[part_types.block.contact_grids]]", '[part_types.block]\nmesh = "meshes/block.obj"\n\n[[part_types.block.contact_grids]]'))
    model = load_model(write(tmp_path, text))
    mesh = model.type_of("block_1").mesh
    assert mesh is not None and Path(mesh) == (tmp_path / "meshes" / "block.obj").resolve()


@pytest.mark.parametrize("relative", [True, False])
def test_shipped_ikea_chair_loads(relative: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    if relative:
        monkeypatch.chdir(ROOT)
        model = load_model(Path("models") / "ikea_chair.toml")
    else:
        model = load_model(ROOT / "models" / "ikea_chair.toml")
    assert model.name == "ikea_chair"
    assert len(model.part_names) == 6
    assert set(model.part_names) == {"left_side", "right_side", "front_beam", "back_beam", "seat", "backrest"}
    assert model.parts_of_type("beam") == ("front_beam", "back_beam")
    assert len(model.type_of("front_beam").group) == 2
    assert model.has_geometry
    assert len(model.rules) == 3


def test_shipped_duplo_loads() -> None:
    model = load_model(ROOT / "models" / "duplo.toml")
    square, rect = model.part_types["brick_2x2"], model.part_types["brick_2x4"]
    assert len(square.group) == 4
    assert len(rect.group) == 2
    assert len(square.contacts) == 8
    assert len(rect.contacts) == 16
    assert sum(c.kind == "stud" for c in rect.contacts) == 8
    assert model.parts_of_type("brick_2x2") == ("square_1", "square_2", "square_3")
    assert model.rule_for("stud", "anti_stud").engage_all is True
    assert model.rule_for("anti_stud", "stud").twists_deg == (0, 90, 180, 270)


# ---------------------------------------------------------------------- file and syntax


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nowhere" / "model.toml"
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    assert_names(info.value, path, "(file)", "no such file")


def test_toml_syntax_error(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(('name = "pegs"', 'name = "pegs')))
    assert_names(error, path, "(syntax)", "line 1")


def test_duplicate_toml_key_is_a_syntax_error(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(('name = "pegs"\n', 'name = "pegs"\nname = "again"\n')))
    assert_names(error, path, "(syntax)")


# ------------------------------------------------------------------------ unknown keys


def test_unknown_top_level_key(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(('name = "pegs"\n', 'name = "pegs"\nversion = 2\n')))
    assert_names(error, path, "version", "unknown key", "description, factors, mating, name, part_colors, part_types, parts")


def test_unknown_key_in_contact(tmp_path: Path) -> None:
    error, path = load_error(
        tmp_path, variant(('hole_1 = { kind = "hole",', 'hole_1 = { kind = "hole", colour = "red",'))
    )
    assert_names(
        error, path, "part_types.block.contacts.hole_1.colour", "unknown key", "kind, normal, position, x_axis"
    )


def test_unknown_key_in_part_type(tmp_path: Path) -> None:
    text = variant(("[[part_types.block.contact_grids]]", '[part_types.block]\nweight = 3\n\n[[part_types.block.contact_grids]]'))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.weight", "contact_grids, contacts, mesh, symmetries")


def test_unknown_key_in_mating_rule(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant((RULE_1, RULE_1 + "strength = 1\n")))
    assert_names(error, path, "mating[0].strength", "engage_all, kinds, twists_deg")


def test_unknown_key_in_symmetry(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant((SYMMETRY, SYMMETRY + "order = 2\n")))
    assert_names(error, path, "part_types.block.symmetries[0].order", "angle_deg, axis, name, permutation, point")


# ------------------------------------------------------------------- parts and names


def test_part_of_unknown_type(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(('peg_1 = "peg"\n', 'peg_1 = "peg"\nx = "wheel"\n')))
    assert_names(error, path, "parts.x", "'wheel'", "block, peg")


def test_missing_parts_table(tmp_path: Path) -> None:
    text = variant(('[parts]\nblock_1 = "block"\nblock_2 = "block"\npeg_1 = "peg"\n', ""))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "parts", "is required")


def test_empty_parts_table(tmp_path: Path) -> None:
    text = variant(('block_1 = "block"\nblock_2 = "block"\npeg_1 = "peg"\n', ""))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "parts", "at least one part")


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (("block_1 = ", "block-1 = "), "parts.block-1"),
        (("hole_1 = { kind", "hole-1 = { kind"), "part_types.block.contacts.hole-1"),
        (('name = "pegs"', 'name = "my-pegs"'), "name"),
        (('kind = "hole", position = [-0.05', 'kind = "ho-le", position = [-0.05'), "part_types.block.contacts.hole_1.kind"),
        (('prefix = "stud"', 'prefix = "st-ud"'), "part_types.block.contact_grids[0].prefix"),
        (('name = "half_turn"', 'name = "half-turn"'), "part_types.block.symmetries[0].name"),
    ],
    ids=["part", "contact", "model", "kind", "grid_prefix", "symmetry"],
)
def test_name_with_dash(tmp_path: Path, edit: tuple[str, str], key: str) -> None:
    error, path = load_error(tmp_path, variant(edit))
    assert_names(error, path, key, "must be a name of letters, digits", "-")


def test_part_type_name_with_dash(tmp_path: Path) -> None:
    text = variant(
        ('peg_1 = "peg"', 'peg_1 = "pe-g"'),
        ("[part_types.peg.contacts]", "[part_types.pe-g.contacts]"),
    )
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.pe-g", "'pe-g'")


# ---------------------------------------------------------------------------- contacts


def test_contact_without_kind(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(('hole_1 = { kind = "hole", ', "hole_1 = { ")))
    assert_names(error, path, "part_types.block.contacts.hole_1.kind", "is required")


@pytest.mark.parametrize(
    ("given", "missing"),
    [
        ("position = [0.05, 0.0, 0.0]", "normal, x_axis"),
        ("normal = [1, 0, 0]", "position, x_axis"),
        ("position = [0.05, 0.0, 0.0], x_axis = [0, 0, 1]", "normal"),
    ],
)
def test_contact_with_partial_geometry(tmp_path: Path, given: str, missing: str) -> None:
    error, path = load_error(tmp_path, variant((HOLE_2, f'hole_2 = {{ kind = "hole", {given} }}')))
    assert_names(error, path, "part_types.block.contacts.hole_2", "position, normal and x_axis", f"missing {missing}")


def test_topology_only_contacts_load(tmp_path: Path) -> None:
    """Contacts with no geometry at all are allowed (the model is then topology-only)."""
    text = variant(
        (HOLE_1, 'hole_1 = { kind = "hole" }'),
        (HOLE_2, 'hole_2 = { kind = "hole" }'),
        (SYMMETRY, '[[part_types.block.symmetries]]\nname = "swap"\npermutation = { hole_1 = "hole_2", hole_2 = "hole_1" }\n'),
    )
    model = load_model(write(tmp_path, text))
    assert model.type_of("block_1").contact("hole_1").pose is None
    assert not model.has_geometry


@pytest.mark.parametrize(
    "vector",
    ["[1, 0]", "[1, 0, 0, 0]", '[1, 0, "0"]', "[inf, 0, 0]", "[nan, 0, 0]", "[true, 0, 0]", '"up"', "[]"],
)
def test_contact_vector_not_three_finite_numbers(tmp_path: Path, vector: str) -> None:
    error, path = load_error(tmp_path, variant(("normal = [1, 0, 0], x_axis", f"normal = {vector}, x_axis")))
    assert_names(error, path, "part_types.block.contacts.hole_2.normal", "must be a list of 3 finite numbers")


def test_contact_position_not_a_vector(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(("position = [-0.05, 0.0, 0.0]", "position = [-0.05, 0.0]")))
    assert_names(error, path, "part_types.block.contacts.hole_1.position", "3 finite numbers")


@pytest.mark.parametrize("x_axis", ["[1, 0, 0]", "[-2, 0, 0]"])
def test_contact_normal_parallel_to_x_axis(tmp_path: Path, x_axis: str) -> None:
    error, path = load_error(tmp_path, variant(("normal = [1, 0, 0], x_axis = [0, 0, 1]", f"normal = [1, 0, 0], x_axis = {x_axis}")))
    assert_names(error, path, "part_types.block.contacts.hole_2.x_axis", "must be perpendicular to normal")


def test_contact_x_axis_not_quite_perpendicular_is_refused_not_straightened(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(("normal = [1, 0, 0], x_axis = [0, 0, 1]", "normal = [1, 0, 0], x_axis = [0.001, 0, 1]")))
    assert_names(error, path, "part_types.block.contacts.hole_2.x_axis", "perpendicular")


def test_contact_zero_normal(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(("normal = [1, 0, 0], x_axis", "normal = [0, 0, 0], x_axis")))
    assert_names(error, path, "part_types.block.contacts.hole_2", "non-zero")


def test_contact_not_a_table(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant((HOLE_1, 'hole_1 = "hole"')))
    assert_names(error, path, "part_types.block.contacts.hole_1", "must be a table")


# ----------------------------------------------------------------------- contact grids


def test_grid_overlapping_explicit_contact(tmp_path: Path) -> None:
    """A grid with prefix 'hole' makes hole_1, hole_2, which the explicit contacts already use."""
    error, path = load_error(tmp_path, variant(('prefix = "stud"\nkind = "stud"', 'prefix = "hole"\nkind = "stud"')))
    assert_names(error, path, "part_types.block.contacts", "duplicate contact names: hole_1, hole_2")


def test_two_grids_with_one_prefix(tmp_path: Path) -> None:
    second = (
        '[[part_types.peg.contact_grids]]\nprefix = "pin"\nkind = "pin"\ncounts = [1, 1]\npitch = 0.01\n'
        'center = [0, 0, 0]\nnormal = [0, 1, 0]\nx_axis = [1, 0, 0]\n'
    )
    text = variant(("[[mating]]\nkinds = [\"hole\"", second + second.replace("[0, 1, 0]", "[0, -1, 0]") + "\n[[mating]]\nkinds = [\"hole\""))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.peg.contacts", "duplicate contact names: pin_1")


@pytest.mark.parametrize("counts", ["[0, 1]", "[2, -1]", "[2]", "[2, 1, 1]", "[2, 1.5]", '"2x1"', "[2.0, 1]"])
def test_grid_bad_counts(tmp_path: Path, counts: str) -> None:
    error, path = load_error(tmp_path, variant((GRID_COUNTS, f"counts = {counts}")))
    assert_names(error, path, "part_types.block.contact_grids[0].counts", "two positive integers")


@pytest.mark.parametrize("pitch", ["0", "-0.02", '"2 cm"', "inf"])
def test_grid_bad_pitch(tmp_path: Path, pitch: str) -> None:
    error, path = load_error(tmp_path, variant(("pitch = 0.02", f"pitch = {pitch}")))
    assert_names(error, path, "part_types.block.contact_grids[0].pitch")


@pytest.mark.parametrize("field", ["prefix", "kind", "counts", "pitch", "center", "normal", "x_axis"])
def test_grid_missing_field(tmp_path: Path, field: str) -> None:
    lines = BASE.split("[[part_types.block.contact_grids]]\n", 1)[1].split("\n\n", 1)[0].splitlines()
    line = next(l for l in lines if l.startswith(f"{field} ="))
    error, path = load_error(tmp_path, variant((line + "\n", "")))
    assert_names(error, path, f"part_types.block.contact_grids[0].{field}", "is required")


def test_grid_normal_parallel_to_x_axis(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(("normal = [0, 0, -1]\nx_axis = [1, 0, 0]", "normal = [0, 0, -1]\nx_axis = [0, 0, 3]")))
    assert_names(error, path, "part_types.block.contact_grids[0].x_axis", "must be perpendicular to normal")


def test_grid_not_an_array_of_tables(tmp_path: Path) -> None:
    text = variant(("[[part_types.block.contact_grids]]", "[part_types.block.contact_grids]"))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.contact_grids", "array of tables")


# -------------------------------------------------------------------------- symmetries


def test_symmetry_with_axis_and_permutation(tmp_path: Path) -> None:
    text = variant((SYMMETRY, SYMMETRY + 'permutation = { hole_1 = "hole_2", hole_2 = "hole_1" }\n'))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.symmetries[0]", "either a rotation", "or a permutation")


def test_symmetry_with_neither_axis_nor_permutation(tmp_path: Path) -> None:
    text = variant((SYMMETRY, '[[part_types.block.symmetries]]\nname = "half_turn"\n'))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.symmetries[0]", "either a rotation", "or a permutation")


def test_symmetry_angle_without_axis(tmp_path: Path) -> None:
    text = variant(("axis = [0, 0, 1]\nangle_deg = 180\n", "angle_deg = 180\n"))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.symmetries[0].axis", "is required")


def test_symmetry_zero_axis(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(("axis = [0, 0, 1]\nangle_deg", "axis = [0, 0, 0]\nangle_deg")))
    assert_names(error, path, "part_types.block.symmetries[0].axis", "non-zero")


def test_symmetry_rotation_moves_contact_to_nothing(tmp_path: Path) -> None:
    """A quarter turn about z takes the hole at -x to -y, where the block has no hole."""
    error, path = load_error(tmp_path, variant(("angle_deg = 180", "angle_deg = 90")))
    assert_names(error, path, "part_types.block.symmetries[0]", "half_turn", "hole_1", "no contact of kind 'hole'")


def test_symmetry_rotation_about_off_centre_point(tmp_path: Path) -> None:
    """The half turn about a vertical axis through x = 0.05 maps hole_2 to x = 0.15: no hole."""
    error, path = load_error(tmp_path, variant(("angle_deg = 180\n", "angle_deg = 180\npoint = [0.05, 0, 0]\n")))
    assert_names(error, path, "part_types.block.symmetries[0]", "no contact of kind")


def test_symmetry_permutation_between_kinds(tmp_path: Path) -> None:
    text = variant((SYMMETRY, '[[part_types.block.symmetries]]\nname = "swap"\npermutation = { hole_1 = "top", top = "hole_1" }\n'))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.symmetries[0]", "'swap'", "another kind")


def test_symmetry_permutation_unknown_contact(tmp_path: Path) -> None:
    text = variant((SYMMETRY, '[[part_types.block.symmetries]]\nname = "swap"\npermutation = { hole_1 = "hole_9", hole_9 = "hole_1" }\n'))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.symmetries[0]", "hole_9")


def test_symmetry_permutation_not_bijective(tmp_path: Path) -> None:
    text = variant((SYMMETRY, '[[part_types.block.symmetries]]\nname = "squash"\npermutation = { hole_1 = "hole_2" }\n'))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.symmetries[0]", "not a permutation")


def test_symmetry_permutation_values_not_names(tmp_path: Path) -> None:
    text = variant((SYMMETRY, '[[part_types.block.symmetries]]\nname = "swap"\npermutation = { hole_1 = 2 }\n'))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.symmetries[0].permutation", "contact names")


def test_valid_permutation_symmetry_loads(tmp_path: Path) -> None:
    text = variant((SYMMETRY, '[[part_types.block.symmetries]]\nname = "swap"\npermutation = { hole_1 = "hole_2", hole_2 = "hole_1" }\n'))
    block = load_model(write(tmp_path, text)).type_of("block_1")
    assert len(block.group) == 2
    swap = next(e for e in block.group if not e.is_identity)
    assert swap.permutation[:3] == (1, 0, 2)
    assert swap.twist_offsets_deg == (0,) * 5


# ------------------------------------------------------------------------- mating rules


@pytest.mark.parametrize("kinds", ['["hole", "wheel"]', '["wheel", "peg_end"]'])
def test_mating_rule_with_unknown_kind(tmp_path: Path, kinds: str) -> None:
    error, path = load_error(tmp_path, variant(('kinds = ["hole", "peg_end"]', f"kinds = {kinds}")))
    assert_names(error, path, "mating[0].kinds", "'wheel'", "hole, peg_end, socket, stud")


@pytest.mark.parametrize("kinds", ['["hole"]', '["hole", "peg_end", "socket"]', '"hole"', '["hole", 1]'])
def test_mating_rule_kinds_not_a_pair(tmp_path: Path, kinds: str) -> None:
    error, path = load_error(tmp_path, variant(('kinds = ["hole", "peg_end"]', f"kinds = {kinds}")))
    assert_names(error, path, "mating[0].kinds", "two contact kinds")


def test_mating_rule_without_kinds(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant((RULE_1, "[[mating]]\ntwists_deg = [0]\n")))
    assert_names(error, path, "mating[0].kinds", "is required")


@pytest.mark.parametrize(
    "twists", ["[0, 360]", "[-90, 0]", "[0, 180, 180]", "[]", "[0, 90.0]", "[true]", "0", '["0"]']
)
def test_mating_rule_bad_twists(tmp_path: Path, twists: str) -> None:
    error, path = load_error(tmp_path, variant((RULE_2_TWISTS, f"twists_deg = {twists}")))
    assert_names(error, path, "mating[1].twists_deg", "distinct integers in [0, 360)")


@pytest.mark.parametrize("value", ['"yes"', "1", "0", "[true]"])
def test_mating_rule_engage_all_not_bool(tmp_path: Path, value: str) -> None:
    error, path = load_error(tmp_path, variant(("engage_all = false", f"engage_all = {value}")))
    assert_names(error, path, "mating[1].engage_all", "true or false")


def test_two_rules_for_one_pair_of_kinds(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant((RULE_1, RULE_1 + '\n[[mating]]\nkinds = ["peg_end", "hole"]\n')))
    assert_names(error, path, "mating", "two mating rules")


def test_symmetry_maps_legal_twist_to_forbidden_one(tmp_path: Path) -> None:
    """The top socket lies on the half turn's axis and turns by 180 degrees under it; a rule that
    allows only twist 0 would make the relabelled joint illegal."""
    error, path = load_error(tmp_path, variant((RULE_2_TWISTS, "twists_deg = [0]")))
    assert_names(error, path, "mating", "socket", "peg_end", "twist 0 into 180")


def test_twist_closure_fine_without_the_symmetry(tmp_path: Path) -> None:
    """The same rule with twist 0 only is fine once the block has no symmetry."""
    model = load_model(write(tmp_path, variant((RULE_2_TWISTS, "twists_deg = [0]"), (SYMMETRY, ""))))
    assert model.rule_for("socket", "peg_end").twists_deg == (0,)
    assert len(model.type_of("block_1").group) == 1


# -------------------------------------------------------------------------------- mesh


def test_mesh_that_does_not_exist(tmp_path: Path) -> None:
    text = variant(("[[part_types.block.contact_grids]]", '[part_types.block]\nmesh = "meshes/block.obj"\n\n[[part_types.block.contact_grids]]'))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.mesh", "no such file", "block.obj")


def test_mesh_not_a_string(tmp_path: Path) -> None:
    text = variant(("[[part_types.block.contact_grids]]", "[part_types.block]\nmesh = 3\n\n[[part_types.block.contact_grids]]"))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "part_types.block.mesh", "path string")


# ------------------------------------------------------------------- other table shapes


def test_missing_name(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(('name = "pegs"\n', "")))
    assert_names(error, path, "name", "is required")


def test_description_not_a_string(tmp_path: Path) -> None:
    error, path = load_error(tmp_path, variant(('description = "two blocks joined by a peg"', "description = 3")))
    assert_names(error, path, "description", "must be a string")


def test_mating_not_an_array_of_tables(tmp_path: Path) -> None:
    text = variant(('name = "pegs"\n', 'name = "pegs"\nmating = "all"\n'), (BASE[BASE.index(RULE_1):], ""))
    error, path = load_error(tmp_path, text)
    assert_names(error, path, "mating", "array of tables")


@pytest.mark.parametrize(
    ("colors", "message"),
    [
        ('peg_9 = "#FF0000"', r"key 'part_colors.peg_9': not a part; parts: block_1, block_2, peg_1"),
        ('peg_1 = "red"', r"key 'part_colors.peg_1': must be a colour \"#RRGGBB\" \(hex sRGB\), got 'red'"),
        ('peg_1 = "#12345G"', r"key 'part_colors.peg_1': must be a colour"),
        ("peg_1 = 7", r"key 'part_colors.peg_1': must be a colour"),
    ],
)
def test_bad_part_colours_are_named(tmp_path: Path, colors: str, message: str) -> None:
    path = write(tmp_path, variant(("[parts]", f"[part_colors]\n{colors}\n\n[parts]")))
    with pytest.raises(ModelFileError, match=message):
        load_model(path)


def test_part_colours_are_srgb_triples_outside_the_fingerprint(tmp_path: Path) -> None:
    coloured = load_model(write(tmp_path, variant(("[parts]", '[part_colors]\npeg_1 = "#FF8000"\n\n[parts]'))))
    plain = load_model(write(tmp_path, BASE, "plain.toml"))
    assert coloured.part_colors == {"peg_1": (1.0, 128 / 255, 0.0)} and plain.part_colors == {}
    assert coloured.fingerprint == plain.fingerprint

