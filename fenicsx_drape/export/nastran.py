r"""NASTRAN bulk data: ``GRID``, ``CTRIA3`` with THETA, one ``PCOMP`` per element.

THETA of a CTRIA3 is the material orientation angle measured from the line G1 → G2,
counter-clockwise about the element normal (G2 − G1) × (G3 − G1) (orientations.py, element
frame). It is set to the warp angle, THETA = ψ(f₁) ∈ [−90°, 90°); the layer angles of the
element's PCOMP are measured from that material axis, warp then weft from the bottom,

    THETA₁ = 0,   THETA₂ = ψ(f₂) − ψ(f₁) = 90° − γ   (reduced to [0°, 180°)),

each layer of thickness t/2 (t = t₀ A₀/A, the draped thickness). Since both the layer
thicknesses and the angle between the yarns change from element to element, every element has
its own PCOMP (PID = EID). Large-field format (``GRID*``, ``CTRIA3*``, ``PCOMP*``: 16 columns
per field) so that angles keep 12 decimals. The MAT8 card (``material_id``, a unidirectional
yarn material, axis 1 along the yarn) is the user's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fenicsx_drape.export.cards import integer, large_field_card, real
from fenicsx_drape.export.orientations import edge_angles, numbering

__all__ = ["write_bulk", "element_angles"]


def element_angles(ply):
    """THETA of every CTRIA3 (the warp angle) and THETA₂ of its PCOMP (weft from warp)."""
    b1, b2 = edge_angles(ply)
    return b1, np.mod(b2 - b1, 180.0)


def write_bulk(path, drape, material_id: int = 1) -> Path:
    """Write the plies of ``drape`` (orientations.DrapeOrientations) as NASTRAN bulk data."""
    path = Path(path)
    out = [f"$ fenicsx-drape export of {drape.scene} at t = {drape.time:.9g} s",
           "$ units: mm, N, t (tonne), s; PCOMP per element: layers warp then weft",
           "BEGIN BULK"]
    ids = numbering(drape.plies)
    for ply, (nid, _) in zip(drape.plies, ids):
        for i, x in zip(nid, ply.points):
            out += large_field_card("GRID", [integer(i, 16), "", *(real(c, 16, "E") for c in x)])
    for ply, (nid, eid) in zip(drape.plies, ids):
        out.append(f"$ ply {ply.name}: {ply.n_elements} elements")
        theta, theta2 = element_angles(ply)
        for k, e in enumerate(eid):
            g = nid[ply.triangles[k]]
            out += large_field_card("CTRIA3", [integer(e, 16), integer(e, 16), *(integer(i, 16) for i in g),
                                     real(theta[k], 16, "E")])
            half = real(0.5 * ply.thickness[k], 16, "E")
            out += large_field_card("PCOMP", [integer(e, 16), real(-ply.thickness[k] / 2, 16, "E"),
                                    real(0.0, 16), "", "", real(0.0, 16), real(0.0, 16), "",
                                    integer(material_id, 16), half, real(0.0, 16), "YES",
                                    integer(material_id, 16), half, real(theta2[k], 16, "E"), "YES"])
    out.append("ENDDATA")
    path.write_text("\n".join(out) + "\n")
    return path
