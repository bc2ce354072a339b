"""Test-data CSV files: a header row naming the columns, then one row per measurement.

Comma-separated; blank lines and lines starting with ``#`` are skipped; the first other line
is the header. Column names are matched without case and surrounding blanks; a column may
carry its unit in brackets (``displacement [mm]``), which is checked against the expected one.
Every error names the file, the line and the column (:class:`FitDataError`).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class FitDataError(ValueError):
    """Test data that cannot be fitted; the message names the file, line and column."""


@dataclass
class DataTable:
    """The rows of one CSV file as columns (numbers as float arrays, words as lists)."""

    path: str
    header: list            # column names, lower case, units stripped
    units: dict             # name → unit given in brackets ("" when none)
    rows: list              # [(line number, [cell, ...]), ...]
    header_line: int = 0    # line number of the header

    def has(self, *names) -> bool:
        return all(n in self.header for n in names)

    def err(self, line, msg):
        where = f"{self.path}, line {line}" if line else self.path
        return FitDataError(f"{where}: {msg}")

    def number(self, name, unit=None, positive=False, nonneg=False) -> np.ndarray:
        """Column ``name`` as floats, finite, optionally > 0 or ≥ 0; its unit, if the header
        gives one, must be ``unit`` (a string, or a tuple of accepted spellings)."""
        j = self._index(name, unit)
        out = np.empty(len(self.rows))
        for k, (line, cells) in enumerate(self.rows):
            text = cells[j].strip()
            try:
                v = float(text)
            except ValueError:
                raise self.err(line, f"column {name!r}: expected a number, got {text!r}") from None
            if not math.isfinite(v):
                raise self.err(line, f"column {name!r}: must be finite, got {text!r}")
            if positive and v <= 0.0:
                raise self.err(line, f"column {name!r}: must be > 0, got {v:g}")
            if nonneg and v < 0.0:
                raise self.err(line, f"column {name!r}: must be >= 0, got {v:g}")
            out[k] = v
        return out

    def word(self, name, choices) -> list:
        """Column ``name`` as lower-case words, each one of ``choices``."""
        j = self._index(name, None)
        out = []
        for line, cells in self.rows:
            w = cells[j].strip().lower()
            if w not in choices:
                raise self.err(line, f"column {name!r}: expected one of {', '.join(choices)}, "
                                     f"got {cells[j].strip()!r}")
            out.append(w)
        return out

    def only(self, *names):
        """Reject columns other than ``names``."""
        extra = [h for h in self.header if h not in names]
        if extra:
            raise self.err(self.header_line, f"unknown column(s) {', '.join(map(repr, extra))}; "
                                             f"expected {', '.join(names)}")

    def _index(self, name, unit):
        if name not in self.header:
            raise self.err(self.header_line, f"no column {name!r} in the header "
                                             f"({', '.join(self.header)})")
        given = self.units[name]
        accepted = (unit,) if isinstance(unit, str) else unit
        if accepted is not None and given and given not in accepted:
            raise self.err(self.header_line, f"column {name!r} is in [{given}], expected "
                                             f"[{accepted[0]}]")
        return self.header.index(name)


def _split_unit(name: str):
    """``"force [N]"`` → ("force", "N"); ``"force"`` → ("force", "")."""
    name = name.strip()
    if name.endswith("]") and "[" in name:
        base, unit = name[:-1].split("[", 1)
        return base.strip().lower(), unit.strip()
    return name.lower(), ""


def read_table(path, min_rows=1) -> DataTable:
    """Read a CSV file of test data (see the module docstring) with at least ``min_rows`` rows."""
    path = Path(path)
    if not path.is_file():
        raise FitDataError(f"test-data file not found: {path}")
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise FitDataError(f"{path}: not a text file: {exc}") from None
    header, header_line, rows = None, 0, []
    for line, cells in enumerate(csv.reader(text.splitlines()), start=1):
        if not cells or all(not c.strip() for c in cells) or cells[0].lstrip().startswith("#"):
            continue
        if header is None:
            header, header_line = cells, line
            continue
        if len(cells) != len(header):
            raise FitDataError(f"{path}, line {line}: {len(cells)} field(s), the header has "
                               f"{len(header)}")
        rows.append((line, cells))
    if header is None:
        raise FitDataError(f"{path}: empty (expected a header row, then data rows)")
    names, units = [], {}
    for h in header:
        n, u = _split_unit(h)
        if not n:
            raise FitDataError(f"{path}, line {header_line}: an empty column name in the header")
        try:
            float(n)
        except ValueError:
            pass
        else:
            raise FitDataError(f"{path}, line {header_line}: the first row must name the "
                               f"columns, got the number {h.strip()!r}")
        if n in units:
            raise FitDataError(f"{path}, line {header_line}: column {n!r} given twice")
        names.append(n)
        units[n] = u
    if len(rows) < min_rows:
        raise FitDataError(f"{path}: {len(rows)} data row(s), at least {min_rows} needed")
    return DataTable(str(path), names, units, rows, header_line)
