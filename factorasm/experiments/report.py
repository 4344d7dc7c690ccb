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
        return f"ablation ({out})\n\n{text_table(rows)}\n\nMarkdown:\n\n{markdown_table(rows)}\n"
    config = json.loads((out / "config.json").read_text())
    per_video = read_table(out / "per_video.csv")
    rows = read_table(summary)
    head = (f"{config['factor']} on {config['data']}: {len(per_video) - 1} test videos in {len(config['folds'])} folds, "
            f"{config['settings']['vocabulary']} vocabulary, "
            f"{'semi-Markov decoding' if config['settings']['sequence_model'] else 'framewise argmax'}")
    text = f"{head}\n\n{text_table(rows)}\n\nMarkdown:\n\n{markdown_table(rows)}\n"
    if (out / "ablation.csv").exists():
        ablation = read_table(out / "ablation.csv")
        text += f"\nablation\n\n{text_table(ablation)}\n\nMarkdown:\n\n{markdown_table(ablation)}\n"
    return text
