r"""LS-DYNA keyword file: ``*NODE``, ``*PART`` per ply, ``*ELEMENT_SHELL_COMPOSITE`` per element.

Each element carries its own layup, two integration-point layers of the woven ply (warp, then
weft, from the bottom), each with a material id, a thickness (half the draped thickness
t = t₀ A₀/A) and an angle B. With the material's AOPT = 0 the material axis a of a shell is
the element edge N1 → N2, and B is the angle from that edge to the layer's yarn direction,
counter-clockwise about the normal (N2 − N1) × (N3 − N1) (orientations.py, element frame):

    B₁ = ψ(f₁),   B₂ = ψ(f₂)   reduced modulo 180° (a yarn is a line).

Triangles are written as degenerate quadrilaterals (N4 = N3). Fixed format: ``*NODE`` I8,
3E16, ``*ELEMENT_SHELL_COMPOSITE`` 10 I8 then cards of MID (I10), THICK (F10), B (F10), an
unused field (10) for two layers per card: B keeps 6 decimals in 10 columns (≤ 5e-7°).
The ``*SECTION_SHELL`` (SECID = part id, e.g. ICOMP = 0 with the element layups) and the
``*MAT`` cards (``material_id``, a unidirectional yarn material with AOPT = 0) are the user's.
"""

from __future__ import annotations

from pathlib import Path

from fenicsx_drape.export.cards import integer, real, text
from fenicsx_drape.export.orientations import edge_angles, numbering

__all__ = ["write_keyword"]


def write_keyword(path, drape, material_id: int = 1) -> Path:
    """Write the plies of ``drape`` (orientations.DrapeOrientations) as an LS-DYNA .k file."""
    path = Path(path)
    out = ["*KEYWORD", "*TITLE", f"fenicsx-drape export of {drape.scene} at t = {drape.time:.9g} s"[:80],
           "$ units: mm, N, t (tonne), s; one part per ply; layers warp then weft"]
    ids = numbering(drape.plies)
    for pid, ply in enumerate(drape.plies, start=1):
        out += ["*PART", text(ply.name, 70)[:70].rstrip(),
                "$#     pid     secid       mid",
                integer(pid, 10) + integer(pid, 10) + integer(material_id, 10)]
    out += ["*NODE", "$#   nid               x               y               z"]
    for ply, (nid, _) in zip(drape.plies, ids):
        out += [integer(i, 8) + "".join(real(c, 16) for c in x) for i, x in zip(nid, ply.points)]
    out.append("*ELEMENT_SHELL_COMPOSITE")
    for pid, (ply, (nid, eid)) in enumerate(zip(drape.plies, ids), start=1):
        b1, b2 = edge_angles(ply)
        out.append(f"$ ply {ply.name}: eid pid n1 n2 n3 n4 / mid1 thick1 b1 _ mid2 thick2 b2")
        for k, e in enumerate(eid):
            n = nid[ply.triangles[k]]
            out.append(integer(e, 8) + integer(pid, 8) + "".join(integer(i, 8) for i in (*n, n[2])))
            half = 0.5 * ply.thickness[k]
            out.append(integer(material_id, 10) + real(half, 10) + real(b1[k], 10, pad=0) + " " * 10
                       + integer(material_id, 10) + real(half, 10) + real(b2[k], 10, pad=0))
    out.append("*END")
    path.write_text("\n".join(out) + "\n")
    return path
