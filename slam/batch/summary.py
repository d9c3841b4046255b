"""DIR/summary.csv and DIR/summary.html of a batch: one row per sequence (columns in
slam/batch/rows.py), the HTML linking the report.html of every run that wrote one."""

from __future__ import annotations

import csv
import html
import io
from pathlib import Path
from typing import Any, Sequence

from slam.batch.rows import COLUMNS, COMPLETE
from slam.atomic_files import write_text_atomic


def _cell(value: Any) -> str:
    return "" if value is None else str(value)


def summary_csv_text(rows: Sequence[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k)) for k in COLUMNS})
    return buf.getvalue()


def counts_line(rows: Sequence[dict]) -> str:
    """'4 sequences: 3 complete, 1 failed' (statuses in order of first appearance)."""
    by_status: dict[str, int] = {}
    for row in rows:
        key = str(row.get("status", "")).split(" (")[0]
        by_status[key] = by_status.get(key, 0) + 1
    return f"{len(rows)} sequences: " + ", ".join(f"{n} {s}" for s, n in by_status.items())


def summary_html_text(rows: Sequence[dict], title: str) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in COLUMNS)
    body = []
    for row in rows:
        cells = []
        for c in COLUMNS:
            text = html.escape(_cell(row.get(c)))
            if c == "name" and _cell(row.get("frames")):  # the run wrote its report
                text = f'<a href="runs/{html.escape(str(row["name"]))}/report.html">{text}</a>'
            cells.append(f"<td>{text}</td>")
        css = "ok" if row.get("status") == COMPLETE else "bad"
        body.append(f'<tr class="{css}">' + "".join(cells) + "</tr>")
    return (
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" + html.escape(title) + "</title>\n"
        "<style>body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse;font-size:13px}"
        "td,th{border:1px solid #ccc;padding:3px 6px;text-align:left}th{background:#eee}"
        "tr.bad td{background:#fdecea}</style></head><body>\n"
        f"<h1>{html.escape(title)}</h1>\n<p>{html.escape(counts_line(rows))}</p>\n"
        f"<table><thead><tr>{head}</tr></thead><tbody>\n" + "\n".join(body) + "\n</tbody></table>\n</body></html>\n"
    )


def write_summary(batch_dir: Path, rows: Sequence[dict]) -> tuple[Path, Path]:
    """Write DIR/summary.csv and DIR/summary.html (atomically); their paths."""
    batch_dir = Path(batch_dir)
    csv_path, html_path = batch_dir / "summary.csv", batch_dir / "summary.html"
    write_text_atomic(csv_path, summary_csv_text(rows))
    write_text_atomic(html_path, summary_html_text(rows, f"slam batch: {batch_dir}"))
    return csv_path, html_path
