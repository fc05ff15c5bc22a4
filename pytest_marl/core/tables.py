"""Aligned plain-text tables for the terminal: the end-of-session summary and the paper report share this layout
(first column left-aligned, the others right-aligned, two spaces between columns, a rule under the header)."""

from __future__ import annotations

from collections.abc import Sequence


def column_widths(columns: Sequence[str], body: Sequence[Sequence[object]]) -> list[int]:
    return [max(len(str(row[i])) for row in [columns, *body]) for i in range(len(columns))]


def text_line(cells: Sequence[object], widths: Sequence[int]) -> str:
    return "  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))


def text_table(columns: Sequence[str], body: Sequence[Sequence[object]]) -> list[str]:
    """Header, rule and one line per row."""
    widths = column_widths(columns, body)
    return [
        text_line(columns, widths),
        text_line(["-" * w for w in widths], widths),
        *(text_line(r, widths) for r in body),
    ]
