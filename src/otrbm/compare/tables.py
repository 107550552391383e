"""Regional tables in the layout of the paper's Appendix A: one row per region, one column per comparison.

Each cell is "mean ± SD" in degrees of the angle difference over the region
(Doste et al. 2019, Appendix A: regions 1–17 AHA, 18–32 RV). CSV has two numeric
columns per comparison (``<name> mean``, ``<name> sd``) plus the node count;
Markdown has the "mean ± sd" cells, as in the paper (with a decimal point).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping

from ..io.atomic import atomic_path
from .angles import RegionStats
from .regions import SEGMENTS

Columns = Mapping[str, Mapping[int, RegionStats | None]]


def table_rows(columns: Columns, segments: tuple[int, ...] = tuple(SEGMENTS)) -> list[dict]:
    """Rows ``{"region", "name", "ventricle", "<col> n", "<col> mean", "<col> sd"}`` (None where empty)."""
    rows = []
    for s in segments:
        name, vent = SEGMENTS[s]
        row: dict = {"region": s, "name": name, "ventricle": vent}
        for col, stats in columns.items():
            st = stats.get(s)
            row[f"{col} n"] = st.n if st else 0
            row[f"{col} mean"] = st.mean if st else None
            row[f"{col} sd"] = st.sd if st else None
        rows.append(row)
    return rows


def csv_text(columns: Columns) -> str:
    """The table as CSV text (empty cells for regions without nodes)."""
    rows = table_rows(columns)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (f"{v:.4f}" if isinstance(v, float) else ("" if v is None else v)) for k, v in r.items()})
    return buf.getvalue()


def markdown_text(columns: Columns, title: str | None = None, decimals: int = 1) -> str:
    """The table as Markdown: Region | Name | one "mean ± sd" column per comparison."""
    cols = list(columns)
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    lines.append("| Region | Name | " + " | ".join(cols) + " |")
    lines.append("| ---: | --- | " + " | ".join("---:" for _ in cols) + " |")
    for s, (name, _) in SEGMENTS.items():
        cells = []
        for c in cols:
            st = columns[c].get(s)
            cells.append(f"{st.mean:.{decimals}f} ± {st.sd:.{decimals}f}" if st else "–")
        lines.append(f"| **{s}** | {name} | " + " | ".join(cells) + " |")
    lines += ["", "Angle difference arccos|f₁·f₂| in degrees, mean ± SD over the nodes of each region "
              "(regions 1–17 AHA, 18–32 RV; see `otrbm.compare.regions`)."]
    return "\n".join(lines) + "\n"


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` atomically (no partial file on failure)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
