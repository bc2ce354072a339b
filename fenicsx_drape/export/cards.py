"""Fixed-width fields of card-image formats (LS-DYNA, OpenRadioss, NASTRAN).

A real number is written with as many digits as fit in its field, so that an angle in
[−90°, 180°) keeps at least 6 decimals in 10 columns (an error ≤ 5e-7°) and 13 in 20.
"""

from __future__ import annotations

__all__ = ["real", "integer", "text", "large_field_card"]


def real(value, width: int, exponent_letter: str = "e", pad: int = 1) -> str:
    """``value`` right-aligned in ``width`` columns with the most digits that fit in
    ``width − pad`` (a decimal point always present; ``pad`` leading blanks keep neighbouring
    fields apart), in exponent notation only if positional notation does not fit."""
    v = float(value)
    out_width, width = width, width - pad
    if v == 0.0:
        return "0.0".rjust(width)
    if 1e-3 <= abs(v) < 10.0 ** (width - 2):
        lead = max(1, len(str(int(abs(v)))))
        for decimals in range(min(width - 2, 15 - lead), -1, -1):
            s = f"{v:.{decimals}f}"
            if "." not in s:
                s += "."
            if len(s) <= width:
                return s.rjust(out_width)
    for digits in range(min(width - 6, 14), 0, -1):
        s = f"{v:.{digits}e}".replace("e", exponent_letter)
        if len(s) <= width:
            return s.rjust(out_width)
    raise ValueError(f"{v!r} does not fit in {width} columns")


def integer(value, width: int) -> str:
    s = str(int(value))
    if len(s) > width:
        raise ValueError(f"{value} does not fit in {width} columns")
    return s.rjust(width)


def text(value, width: int) -> str:
    s = str(value)
    if len(s) > width:
        raise ValueError(f"{value!r} does not fit in {width} columns")
    return s.ljust(width)


def large_field_card(keyword: str, fields) -> list:
    """A NASTRAN large-field card: ``keyword*`` in 8 columns, then 4 fields of 16 columns per
    line, continued on lines that start with ``*``."""
    lines, first = [], True
    for k in range(0, max(len(fields), 1), 4):
        head = text(keyword + "*", 8) if first else "*".ljust(8)
        lines.append((head + "".join(f.rjust(16) for f in fields[k:k + 4])).rstrip())
        first = False
    return lines
