"""The CSV formats of the test data (docs/fit.md), read into arrays.

- bias extension: ``displacement [mm], force [N]``;
- picture frame: ``displacement [mm], force [N]`` (the frame's diagonal pull) or
  ``shear_angle [deg], shear_force [N]`` (γ and F_s = F / (2 cos θ) directly);
- Peirce cantilever: ``direction, overhang [mm]`` (warp or weft; one row per specimen);
- cantilever profile: ``direction, overhang [mm], x [mm], z [mm]`` (one row per measured
  point; the rows of a specimen share its direction and overhang).

Units in brackets are optional; when given they must be these.
"""

from __future__ import annotations

import numpy as np

from fenicsx_drape.fit.csvdata import FitDataError, read_table
from fenicsx_drape.fit.shear import PictureFrame

DIRECTIONS = ("warp", "weft")
DEGREES = ("deg", "°", "degree", "degrees")


def read_bias_extension(path):
    """(d [mm], F [N]) of a bias-extension curve."""
    t = read_table(path, min_rows=2)
    t.only("displacement", "force")
    return t.number("displacement", "mm", nonneg=True), t.number("force", "N")


def read_picture_frame(path, side):
    """(γ [rad], F_s [N]) of a picture-frame curve, converted from (d, F) when the file gives
    the frame's pull (frame side ``side`` [mm])."""
    t = read_table(path, min_rows=2)
    if t.has("shear_angle", "shear_force"):
        t.only("shear_angle", "shear_force")
        return np.radians(t.number("shear_angle", DEGREES, nonneg=True)), \
            t.number("shear_force", "N")
    if t.has("displacement", "force"):
        t.only("displacement", "force")
        d, F = t.number("displacement", "mm", nonneg=True), t.number("force", "N")
        try:
            return PictureFrame(float(side)).shear_force(d, F)
        except ValueError as exc:
            raise FitDataError(f"{path}: {exc}") from None
    raise t.err(t.header_line, f"expected the columns displacement, force or shear_angle, "
                               f"shear_force; got {', '.join(t.header)}")


def read_peirce(path):
    """(directions, overhangs [mm]) of Peirce cantilever specimens."""
    t = read_table(path, min_rows=1)
    t.only("direction", "overhang")
    return t.word("direction", DIRECTIONS), t.number("overhang", "mm", positive=True)


def read_profile(path):
    """(directions, overhangs, x, z) of measured cantilever profiles [mm]."""
    t = read_table(path, min_rows=2)
    t.only("direction", "overhang", "x", "z")
    return (t.word("direction", DIRECTIONS), t.number("overhang", "mm", positive=True),
            t.number("x", "mm"), t.number("z", "mm"))
