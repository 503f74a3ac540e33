"""A table reference's CSV file: rows ``x, y, theta``, one per step of the period."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from .errors import ScenarioError
from .fileio import read_text
from .validation import MAX_PERIOD

__all__ = ["read_reference_csv"]


def read_reference_csv(path: str | Path) -> tuple[tuple[float, float, float], ...]:
    """Read ``x, y, theta`` rows; ``#`` comments and one header line ``x,y,theta`` are allowed.

    Args:
        path: the CSV file.

    Returns:
        The rows as float triples (at least 2, at most :data:`~gpijax.validation.MAX_PERIOD`).

    Raises:
        ScenarioError: an unreadable file, a row that is not 3 finite numbers (naming its line),
            too few or too many rows.
    """
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"reference.file: {str(path)!r} is a directory")
    text = read_text(path, "reference.file")
    rows = []
    for lineno, raw in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [c.strip() for c in raw]
        if not cells or cells == [""] or cells[0].startswith("#"):
            continue
        if not rows and [c.lower() for c in cells] == ["x", "y", "theta"]:
            continue
        if len(cells) != 3:
            raise ScenarioError(
                f"{path.name} line {lineno}: expected 3 numbers x,y,theta, got {len(cells)} fields"
            )
        try:
            vals = tuple(float(c) for c in cells)
        except ValueError:
            raise ScenarioError(
                f"{path.name} line {lineno}: not a number in {','.join(cells)!r}"
            ) from None
        if not all(math.isfinite(v) for v in vals):
            raise ScenarioError(f"{path.name} line {lineno}: non-finite value")
        rows.append(vals)
        if len(rows) > MAX_PERIOD:
            raise ScenarioError(f"{path.name}: more than {MAX_PERIOD:,} rows (the period limit)")
    if len(rows) < 2:
        raise ScenarioError(
            f"{path.name}: a reference table needs at least 2 rows, got {len(rows)}"
        )
    return tuple(rows)
