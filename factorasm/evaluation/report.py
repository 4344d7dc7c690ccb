"""``factorasm report OUT``: a run's tables as aligned text and as Markdown."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from factorasm.errors import FactorasmError


def read_table(path: Path) -> list[list[str]]:
    """The rows of a CSV file, header first."""
    with path.open(newline="") as stream:
        return list(csv.reader(stream))


def text_table(rows: list[list[str]]) -> str:
    """Rows as columns padded to their widest cell."""
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown_table(rows: list[list[str]]) -> str:
    """Rows as a GitHub Markdown table (``+/-`` as the plus-minus sign)."""
    cells = [[cell.replace("+/-", " ± ") for cell in row] for row in rows]
    lines = ["| " + " | ".join(cells[0]) + " |", "|" + "---|" * len(cells[0])]
    lines += ["| " + " | ".join(row) + " |" for row in cells[1:]]
    return "\n".join(lines)


F1_NOTE = ("F1@k: segmental F1 at IoU >= k% (Lea et al., CVPR 2017). \"mean over videos\": each test video's "
           "F1, mean +/- std; \"pooled over videos\": TP, FP and FN summed over all test videos, then one F1 "
           "(MS-TCN's convention, Abu Farha and Gall, CVPR 2019). Overlap Score: mean over true segments of the "
           "best same-label IoU (Lea, Vidal and Hager, ICRA 2016).")
"""What the F1 and overlap columns mean, printed under a table that has them."""


def _notes(rows: list[list[str]]) -> str:
    """:data:`F1_NOTE` when the table has a pooled F1 column."""
    return f"\n{F1_NOTE}\n" if any("pooled" in cell for cell in rows[0]) else ""


def report(out: str | Path) -> str:
    """The summary (and the ablation, where the run has one), each as text and as Markdown,
    with the run's factor, folds and finished videos."""
    out = Path(out)
    summary = out / "summary.csv"
    if not summary.exists():
        ablation = out / "ablation.csv"
        if not ablation.exists():
            raise FactorasmError(f"{out} holds no summary.csv or ablation.csv (is it a crossval --out folder?)")
        rows = read_table(ablation)
        return f"ablation ({out})\n\n{text_table(rows)}\n\nMarkdown:\n\n{markdown_table(rows)}\n{_notes(rows)}"
    config = json.loads((out / "config.json").read_text())
    if "cells" in config:  # a blocks run
        return _blocks_report(out, config)
    per_video = read_table(out / "per_video.csv")
    rows = read_table(summary)
    head = (f"{config['factor']} on {config['data']}: {len(per_video) - 1} test videos in {len(config['folds'])} folds, "
            f"{config['settings']['vocabulary']} vocabulary, "
            f"{'semi-Markov decoding' if config['settings']['sequence_model'] else 'framewise argmax'}")
    text = f"{head}\n\n{text_table(rows)}\n\nMarkdown:\n\n{markdown_table(rows)}\n{_notes(rows)}"
    if (out / "ablation.csv").exists():
        ablation = read_table(out / "ablation.csv")
        text += f"\nablation\n\n{text_table(ablation)}\n\nMarkdown:\n\n{markdown_table(ablation)}\n"
    return text


def _blocks_report(out: Path, config: dict) -> str:
    """A blocks run's results and ablation tables, with the paper's figures (``paper.csv``); a
    joint run's one table."""
    joint = config["segments"] == "joint"
    cut = f"joint segmentation on a {config['bin_s']:g} s grid" if joint else "ground-truth segments"
    head = (f"blocks experiment on {config['data']}: {len(config['folds'])} folds over "
            f"{sum(len(f) for f in config['folds'])} keyframed videos, {cut}, fusing {', '.join(config['factors'])}")
    parts = [head]
    tables = (("results", "summary.csv"),) if joint else (
        ("results", "summary.csv"), ("ablation", "ablation.csv"), ("the paper's figures", "paper.csv"))
    for title, name in tables:
        rows = read_table(out / name)
        parts.append(f"{title}\n\n{text_table(rows)}\n\nMarkdown:\n\n{markdown_table(rows)}")
    return "\n\n".join(parts) + "\n"
