"""The README's Quick start commands are the ones CI runs, and its main-job table is what the main job gives."""

from __future__ import annotations

import csv
import json

import pytest

from tests.conftest import ROOT

MODEL = ROOT / "models" / "ikea_chair.toml"

TEST_COMMAND = 'python -m pip install torch==2.13.0 && python -m pip install -e ".[test]" && python -m pytest -q'
MAIN_COMMAND = "python -m pip install torch==2.13.0 && python -m pip install -e . && factorasm crossval models/ikea_chair.toml"


def test_readme_quick_start_has_exactly_the_two_commands():
    readme = (ROOT / "README.md").read_text()
    quick_start = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = [line.strip() for line in quick_start.splitlines() if line.startswith("    python -m pip")]
    assert commands == [MAIN_COMMAND, TEST_COMMAND]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert TEST_COMMAND in ci


# ------------------------------------------------------------------ the main job's table

MAIN_JOB_RECORD = ROOT / "benchmarks" / "results" / "main_job"
FIGURES = "### Figures on the calibrated twin"


def markdown_tables(text: str) -> list[list[list[str]]]:
    """Every GitHub Markdown table in ``text``: rows of cells, header first, the ``|---|`` rule left out."""
    tables, rows = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            if not all(set(cell) <= {"-", ":"} for cell in cells):
                rows.append(cells)
        elif rows:
            tables.append(rows)
            rows = []
    return tables


def as_summary(rows: list[list[str]]) -> dict[str, dict[str, str]]:
    """A summary table's rows (header first) as ``{row: {column: value}}``, ``±`` read as ``+/-``."""
    header, *body = rows
    return {row[0]: {column: cell.replace(" ± ", "+/-") for column, cell in zip(header[1:], row[1:])}
            for row in body}


def readme_main_job_table() -> dict[str, dict[str, str]]:
    """The main job's table in the README's "Figures on the calibrated twin" (its header starts name, Accuracy)."""
    section = (ROOT / "README.md").read_text().split(FIGURES, 1)[1].split("\n## ", 1)[0]
    found = [table for table in markdown_tables(section) if table[0][:2] == ["name", "Accuracy"]]
    assert len(found) == 1, f"{FIGURES} should hold one main-job table (name | Accuracy | ...), found {len(found)}"
    return as_summary(found[0])


def csv_summary(path) -> dict[str, dict[str, str]]:
    with path.open(newline="") as stream:
        return as_summary(list(csv.reader(stream)))


def per_video(path) -> list[dict[str, str]]:
    """A run's per_video.csv rows without the wall-time column ``seconds``."""
    with path.open(newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert rows and "seconds" in rows[0]
    return [{column: value for column, value in row.items() if column != "seconds"} for row in rows]


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    """The Quick start's main job, ``factorasm crossval models/ikea_chair.toml``, through its library
    function: the pose graph (the model file's first factor), 18 leave-one-out folds, closed
    vocabulary, semi-Markov decoding, on the cached seed-0 twin of the default configuration, two
    local workers (results are identical across executors). About 40 s on two cores."""
    from factorasm.executors import make_executor
    from factorasm.experiments.crossval_runs import crossval

    out = tmp_path_factory.mktemp("main_job") / "run"
    with make_executor("local", 2) as executor:
        runs = crossval(MODEL, out=out, plots=False, executor=executor)  # the command's defaults but the folder
    return csv_summary(out / "summary.csv"), out, runs.text()


def test_markdown_tables_and_summaries_are_read_cell_by_cell():
    text = "intro\n| name | Accuracy |\n|---|---|\n| assembly | 77.0 ± 8.5 |\n\n| a |\n|---|\n| b |\n"
    tables = markdown_tables(text)
    assert tables == [[["name", "Accuracy"], ["assembly", "77.0 ± 8.5"]], [["a"], ["b"]]]
    assert as_summary(tables[0]) == {"assembly": {"Accuracy": "77.0+/-8.5"}}


def test_the_readme_main_job_table_is_what_the_main_job_gives(main_job):
    table, out, _ = main_job
    assert readme_main_job_table() == table, "the README's main-job table differs from a fresh run of the main job"
    assert csv_summary(out / "summary.csv") == table


def test_the_main_job_record_is_what_the_main_job_gives(main_job):
    table, out, text = main_job
    assert csv_summary(MAIN_JOB_RECORD / "summary.csv") == table
    assert per_video(MAIN_JOB_RECORD / "per_video.csv") == per_video(out / "per_video.csv")
    printed = (MAIN_JOB_RECORD / "printed.txt").read_text()
    assert as_summary(markdown_tables(printed)[0]) == table
    # what the command prints, to the character, but the first line (it names the twin's cache folder)
    assert text.strip().splitlines()[1:] == printed.strip().splitlines()[1:]


# ------------------------------------------------------------------ the 5-seed table

SEEDS_RECORD = ROOT / "benchmarks" / "results" / "crossval_seeds" / "seeds.csv"
SEED_COLUMNS = ("assembly_accuracy", "assembly_edit", "assembly_overlap", "assembly_f1@50",
                "action_accuracy", "action_edit", "action_overlap")
CELLS = {("pose graph", "semi-Markov"): "pose_graph-{}-segmental",
         ("pose graph", "framewise argmax"): "pose_graph-{}-framewise",
         ("paper's pairwise", "semi-Markov"): "pairwise_translation-{}-segmental",
         ("paper's pairwise", "framewise argmax"): "pairwise_translation-{}-framewise"}


def test_the_readme_seed_table_is_the_recorded_seeds_csv():
    """Every row of the README's 5-seed table but the paper's is a cell of the record, to the digit
    (``mean+/-std (+/-std over seeds)`` printed as ``mean ± std (std)``, the best row in bold)."""
    section = (ROOT / "README.md").read_text().split(FIGURES, 1)[1].split("\n## ", 1)[0]
    found = [table for table in markdown_tables(section) if table[0][:3] == ["factor", "decoding", "vocabulary"]]
    assert len(found) == 1
    with SEEDS_RECORD.open(newline="") as stream:
        record = {row["cell"]: row for row in csv.DictReader(stream)}
    shown = {}
    for factor, decoding, vocabulary, *cells in found[0][1:]:
        if factor.startswith("*"):
            continue
        cell = CELLS[factor, decoding].format(vocabulary)
        shown[cell] = [c.strip("*").replace(" ± ", "+/-", 1).replace(" (", " (+/-") for c in cells]
        assert record[cell]["seeds"] == "5"
    assert shown == {cell: [record[cell][c] for c in SEED_COLUMNS] for cell in record}


IMU_RECORDS = ROOT / "benchmarks" / "results" / "imu_connections"


def test_the_readme_connection_table_is_the_recorded_runs_summary():
    """The IMU section's table (header 'connection classifier'): its seed-0 rows are
    seed0/summary.csv, its seed-1 rows seed1/summary.csv."""
    found = [t for t in markdown_tables((ROOT / "README.md").read_text()) if t[0][0] == "connection classifier"]
    assert len(found) == 1
    table = as_summary(found[0])
    seed0, seed1 = (csv_summary(IMU_RECORDS / f"seed{k}" / "summary.csv") for k in (0, 1))
    columns = ("Accuracy", "Precision", "Recall", "F1")
    for name in ("TCN (magnitudes, ours)", "speed agreement (training-free)", "TCN (paper)"):
        assert table[name] == {c: seed0[name][c] for c in columns}
    assert table["*seed 1, no setting chosen on it:* TCN (magnitudes)"] == seed1["TCN (magnitudes, ours)"]
    assert table["*seed 1:* speed agreement"] == seed1["speed agreement (training-free)"]


def test_the_readme_calibration_table_is_the_recorded_seed_2_runs():
    """The table of recipes tried on seed 2 (header 'recipe, on seed 2'): each row's TCN F1 and
    IMU-only edit are its record's, and its training seconds the sum over its folds."""
    found = [t for t in markdown_tables((ROOT / "README.md").read_text()) if t[0][0] == "recipe, on seed 2"]
    assert len(found) == 1
    header, *rows = found[0]
    assert header[1:] == ["TCN F1", "IMU-only edit", "5-fold training"]
    folders = {"10 Hz magnitudes": "mag10", "5 Hz magnitudes (the default)": "mag5",
               "5 Hz relative": "rel5", "5 Hz magnitudes, causal": "causal5"}
    assert [r[0] for r in rows] == list(folders)
    for name, f1, edit, seconds in rows:
        record = IMU_RECORDS / "calibration_seed2" / folders[name]
        summary = csv_summary(record / "summary.csv")
        tcn = next(row for key, row in summary.items() if key.startswith("TCN (") and "paper" not in key)
        assert f1.replace(" ± ", "+/-") == tcn["F1"]
        assert edit.replace(" ± ", "+/-") == json.loads((record / "imu_assembly.json").read_text())[0]["edit"]
        total = sum(json.loads(p.read_text())["seconds"] for p in (record / "folds").glob("fold_*.json"))
        assert seconds.split(" s")[0].replace(",", "") == f"{total:.0f}"


def test_the_readme_imu_only_rows_are_the_recorded_rows():
    found = [t for t in markdown_tables((ROOT / "README.md").read_text()) if t[0] == ["IMU only", "assembly edit"]]
    assert len(found) == 1
    readme = [cell.replace(" ± ", "+/-") for _, cell in found[0][1:]]
    recorded = json.loads((IMU_RECORDS / "seed0" / "imu_assembly.json").read_text())
    assert readme == [row["edit"] for row in recorded]

IMAGE_RECORDS = ROOT / "benchmarks" / "results" / "image_assembly"


def _image_cells(summary: dict) -> list[str]:
    """A run's row of the README's image table, as the README writes it."""
    edit = summary["video_only_edit"].replace("+/-", " ± ")
    best = f"{100 * summary['true_state_best']:.1f}% of {summary['true_state_best_of']}"
    mm, deg = summary["pose_error_mm"], summary["pose_error_deg"]
    return [edit, best, f"{mm['median']:.2f} mm / {deg['median']:.2f}°", f"{mm['p90']:.2f} mm / {deg['p90']:.2f}°"]


def test_the_readme_image_table_is_the_recorded_runs():
    """The image factor's table (header 'template registration'): its seed-0 and seed-1 rows
    are seedN/summary.json of benchmarks/results/image_assembly."""
    found = [t for t in markdown_tables((ROOT / "README.md").read_text()) if t[0][0] == "template registration"]
    assert len(found) == 1
    header, *rows = found[0]
    assert header[1:] == ["VIDEO-only edit", "true state best", "pose error, median", "pose error, 90th percentile"]
    by_name = {r[0]: r[1:] for r in rows}
    for seed, name in ((0, "seed 0 (the default)"), (1, "seed 1, nothing tuned on it")):
        summary = json.loads((IMAGE_RECORDS / f"seed{seed}" / "summary.json").read_text())
        assert by_name[name] == _image_cells(summary)
    assert by_name["paper (Jones et al.'s registration)"][0] == "43.5 ± 23.0"


def test_the_readme_kappa_table_is_the_recorded_seed_2_grid():
    found = [t for t in markdown_tables((ROOT / "README.md").read_text()) if t[0][0] == "kappa, on seed 2"]
    assert len(found) == 1
    header, *rows = found[0]
    assert header[1:] == ["true state best", "true state in the best 3"]
    recorded = json.loads((IMAGE_RECORDS / "calibration_seed2" / "kappa.json").read_text())
    assert rows == [[f"{r['kappa']:g}" + (" (the default)" if r["kappa"] == 1 else ""),
                     f"{100 * r['true_best']:.1f}%", f"{100 * r['true_in_top3']:.1f}%"] for r in recorded]


def _route_cells(figures: dict) -> list[str]:
    """A route's row of the README's route table, as the README writes it."""
    hands = figures["by_hands"]
    mm, deg = figures["pose_error_mm"], figures["pose_error_deg"]
    return [figures["video_only_edit"].replace("+/-", " ± "), f"{100 * figures['true_state_best']:.1f}%",
            f"{100 * figures['true_state_best_shared']:.1f}%", f"{100 * figures['stud_offset_precision']:.1f}%",
            f"{100 * hands['hands']['true_state_best_shared']:.1f}% / {100 * hands['clear']['true_state_best_shared']:.1f}%",
            f"{mm['median']:.2f} mm / {deg['median']:.2f}°", f"{mm['p90']:.2f} mm / {deg['p90']:.2f}°"]


def test_the_readme_route_table_is_the_recorded_comparison():
    """The routes' table (header 'route'): each row is seedN/routes.json of the image records."""
    found = [t for t in markdown_tables((ROOT / "README.md").read_text()) if t[0][0] == "route"]
    assert len(found) == 1
    header, *rows = found[0]
    assert header[1:] == ["VIDEO-only edit", "true state best", "ties shared", "truth above its stud-offset rivals",
                          "ties shared, hands over / clear", "pose error, median", "pose error, 90th percentile"]
    expected = []
    for seed in (0, 1):
        table = json.loads((IMAGE_RECORDS / f"seed{seed}" / "routes.json").read_text())
        for route, name in (("template_registration", "template registration"), ("pose_graph", "pose graph")):
            expected.append([f"{name}, seed {seed}", *_route_cells(table[route])])
    assert rows == expected


def test_the_readme_route_calibration_table_is_the_recorded_seed_2_grid():
    found = [t for t in markdown_tables((ROOT / "README.md").read_text()) if t[0][0] == "loss, floors (on seed 2)"]
    assert len(found) == 1
    header, *rows = found[0]
    assert header[1:] == ["true state best, ties shared", "at prior volume (m^3)"]
    recorded = json.loads((IMAGE_RECORDS / "calibration_seed2" / "pose_graph_route.json").read_text())
    expected = []
    for r in recorded:
        volumes = r["true_best_by_volume"]
        best = max(volumes, key=lambda v: volumes[v])
        default = " (the default)" if (r["robust"], r["floor_m"]) == ("cauchy", 0.002) else ""
        expected.append([f"{r['robust']}, {1000 * r['floor_m']:g} mm / {r['floor_deg']:g}°{default}",
                         f"{100 * r['true_best']:.1f}%", best])
    assert rows == expected


def _records(name: str) -> dict[int, list[list[str]]]:
    with_seed = {}
    for seed in (0, 1):
        with (ROOT / "benchmarks" / "results" / "blocks_crossval" / f"seed{seed}" / name).open(newline="") as handle:
            with_seed[seed] = list(csv.reader(handle))
    return with_seed


def test_the_readme_blocks_tables_are_the_recorded_runs():
    """The blocks experiment's two tables: each seed's cells are seedN/summary.csv and
    seedN/ablation.csv of benchmarks/results/blocks_crossval, to the digit."""
    text = (ROOT / "README.md").read_text()
    results = [t for t in markdown_tables(text) if t[0][1:2] == ["seed 0: assembly edit"]]
    ablation = [t for t in markdown_tables(text) if t[0][1:3] == ["seed 0", "rel. impr."]]
    assert len(results) == 1 and len(ablation) == 1
    summary, table = _records("summary.csv"), _records("ablation.csv")
    plain = [[cell.replace("+/-", " ± ") for cell in row] for row in summary[0]]
    assert [row[0] for row in results[0][1:]] == [row[0] for row in plain[1:]]
    for row, first, second in zip(results[0][1:], summary[0][1:], summary[1][1:]):
        assert row[1:5] == [c.replace("+/-", " ± ") for c in (first[1], first[2], second[1], second[2])]
    assert [row[0] for row in ablation[0][1:]] == [row[0] for row in table[0][1:]]
    for row, first, second in zip(ablation[0][1:], table[0][1:], table[1][1:]):
        assert row[1:5] == [first[1].replace("+/-", " ± "), first[2], second[1].replace("+/-", " ± "), second[2]]
        assert row[7] == first[3]


def test_the_readme_joint_blocks_table_is_the_recorded_run():
    """The joint-segmentation table is seed 0's joint_seed0/summary.csv of
    benchmarks/results/blocks_crossval, to the digit."""
    text = (ROOT / "README.md").read_text()
    tables = [t for t in markdown_tables(text) if t[0][0] == "joint, seed 0"]
    assert len(tables) == 1
    with (ROOT / "benchmarks" / "results" / "blocks_crossval" / "joint_seed0" / "summary.csv").open(newline="") as handle:
        recorded = list(csv.reader(handle))
    assert tables[0][0][1:] == recorded[0][1:]
    assert tables[0][1:] == [[cell.replace("+/-", " ± ") for cell in row] for row in recorded[1:]]
