"""Writing benchmark outputs: JSON with stable keys, Markdown tables, the machine description.

Every benchmark writes ``<out>/<name>.json`` and ``<out>/<name>.md`` through
:func:`write_report`. The JSON layout is the same for all of them::

    {"benchmark": name, "schema_version": 1, "command": [...], "settings": {...},
     "results": {...}, "run": {"machine": {...}, "wall_s": ..., "created_utc": ...}}

``results`` is computed from the data and seeds only (rerunning gives the same bytes there);
``run`` holds what legitimately changes between runs (machine, wall time, date).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from masslift.core.machine import machine_info, machine_line
from masslift.fileio import atomic_write_json, atomic_write_text, to_jsonable

SCHEMA_VERSION = 1


def in_order(table: dict[str, Any] | None, order: Sequence[str]) -> dict[str, Any] | None:
    """``table`` with the keys of ``order`` first, in that order: stored JSON sorts its keys,
    a report lists its rows in the order of the run."""
    if table is None:
        return None
    return {k: table[k] for k in order if k in table} | {
        k: v for k, v in table.items() if k not in order
    }


def format_number(value: Any, digits: int = 3) -> str:
    """Compact table cell: ``digits`` significant figures, ``-`` for missing values."""
    if value is None:
        return "-"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not math.isfinite(v):
            return "-"
        if v == 0.0:
            return "0"
        if 1e-3 <= abs(v) < 1e6:
            # Fixed notation with `digits` significant figures, never fewer than 0 decimals.
            decimals = max(0, digits - 1 - int(math.floor(math.log10(abs(v)))))
            return f"{v:.{decimals}f}"
        return f"{v:.{max(digits - 1, 0)}e}"
    return str(value)


def format_ci(value: Any, lo: Any, hi: Any, digits: int = 3) -> str:
    """``"0.912 [0.85, 0.95]"``; without bounds just the value."""
    if lo is None or hi is None or any(_is_nan(v) for v in (lo, hi)):
        return format_number(value, digits)
    return (
        f"{format_number(value, digits)} [{format_number(lo, digits)}, {format_number(hi, digits)}]"
    )


def _is_nan(v: Any) -> bool:
    return isinstance(v, float | np.floating) and not math.isfinite(float(v))


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]], digits: int = 3) -> str:
    """A GitHub Markdown table; numbers formatted by :func:`format_number`, text left as is."""
    if not header:
        raise ValueError("markdown_table: empty header")
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise ValueError(
                f"markdown_table: row {i} has {len(row)} cells, header has {len(header)}"
            )
    cells = [[c if isinstance(c, str) else format_number(c, digits) for c in row] for row in rows]
    numeric = [
        all(not isinstance(row[j], str) or _looks_numeric(row[j]) for row in rows) and bool(rows)
        for j in range(len(header))
    ]
    lines = ["| " + " | ".join(_escape(h) for h in header) + " |"]
    lines.append("|" + "|".join("---:" if n else "---" for n in numeric) + "|")
    lines += ["| " + " | ".join(_escape(c) for c in row) + " |" for row in cells]
    return "\n".join(lines) + "\n"


def pivot_rows(
    per_column: Mapping[str, Mapping[str, Mapping[str, Any]]], cell
) -> list[tuple[str, Mapping[str, Any], list[str]]]:
    """``{column: {group: m}}`` -> ``[(group, first m of the group, [cell(m) or "-" per column])]``,
    groups sorted: the shape of the per-category / per-material tables."""
    groups = sorted({g for per in per_column.values() for g in per})
    out = []
    for g in groups:
        first = next(per[g] for per in per_column.values() if g in per)
        cells = ["-" if per.get(g) is None else cell(per[g]) for per in per_column.values()]
        out.append((g, first, cells))
    return out


def _looks_numeric(text: str) -> bool:
    head = text.split(" ", 1)[0]
    try:
        float(head)
    except ValueError:
        return head == "-"
    return True


def _escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def write_report(
    out_dir: str | os.PathLike,
    name: str,
    *,
    settings: Mapping[str, Any],
    results: Mapping[str, Any],
    markdown: str,
    wall_s: float,
    command: Sequence[str] | None = None,
    machine: Mapping[str, Any] | None = None,
) -> tuple[Path, Path]:
    """Write ``<out_dir>/<name>.json`` and ``<name>.md`` atomically; return both paths.

    The Markdown gets a footer with the command, machine and wall time, so a table pasted into
    RESULTS.md carries its provenance.
    """
    if not name or "/" in name:
        raise ValueError(f"write_report: bad report name {name!r}")
    out = Path(out_dir)
    machine = dict(machine) if machine is not None else machine_info()
    cmd = list(command) if command is not None else ["masslift", *sys.argv[1:]]
    payload = {
        "benchmark": name,
        "schema_version": SCHEMA_VERSION,
        "command": cmd,
        "settings": to_jsonable(settings),
        "results": to_jsonable(results),
        "run": {
            "machine": to_jsonable(machine),
            "wall_s": float(wall_s),
            "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        },
    }
    footer = (
        f"\nCommand: `{' '.join(cmd)}`  \n"
        f"Machine: {machine_line(machine)}  \n"
        f"Wall time: {wall_s:.1f} s\n"
    )
    json_path = atomic_write_json(out / f"{name}.json", payload)
    md_path = atomic_write_text(out / f"{name}.md", markdown.rstrip("\n") + "\n" + footer)
    return json_path, md_path
