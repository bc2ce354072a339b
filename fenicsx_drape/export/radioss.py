r"""OpenRadioss starter blocks: the draped mesh (``/NODE``, ``/PART``, ``/SH3N``, ``/GRSH3N``),
one ``/PLY`` per ply and its ``/DRAPE`` with two slices per element (warp, weft).

A ply-based composite (``/PROP/TYPE17`` or ``/PROP/PCOMPP`` with ``/STACK``) takes the first
orthotropy direction of a ply in an element as the projection of the property's reference
vector V onto the element, p = (V − (V·n) n)/|…|, rotated about the element normal n by the
ply's angle Δφ (``/PLY``) and then by the element's drape increment θ_drape (``/DRAPE``). Here
Δφ = θ₀, the ply's warp angle in the scene (for V = x, the reference warp direction of a flat
ply), and each slice gets

    θ_drape,k = ψ_V(f_k) − θ₀,   ψ_V(d) = atan2(d·(n × p), d·p),

reduced modulo 180° to [−90°, 90°) for the warp slice and to [0°, 180°) for the weft slice
(θ_drape ≈ 0° and 90° on an undeformed ply), with the thinning factor t/t₀ = A₀/A of the
element on both slices. V must not be normal to an element (there p is undefined: an error).
Fixed format of 10-column fields, reals in 20 columns (13 decimals). The file is an include
for the user's starter deck, which holds ``/BEGIN``, the materials (``material_id``: a
unidirectional yarn law, direction 1 along the yarn) and the property (``property_id``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fenicsx_drape.export.cards import integer, real, text
from fenicsx_drape.export.orientations import line_angle, numbering

__all__ = ["write_radioss", "drape_increments", "reference_axes"]


def reference_axes(ply, reference=(1.0, 0.0, 0.0)):
    """p (projection of V on each element) and q = n × p, (m, 3) each."""
    V = np.asarray(reference, dtype=float)
    n = ply.normal
    p = V[None, :] - (n @ V)[:, None] * n
    norm = np.linalg.norm(p, axis=1)
    if np.any(norm < 1e-6 * np.linalg.norm(V)):
        bad = int(np.argmin(norm))
        raise ValueError(f"ply {ply.name}: the reference vector {tuple(V)} is normal to element "
                         f"{bad} (no projected reference direction); choose another reference")
    p /= norm[:, None]
    return p, np.cross(n, p)


def drape_increments(ply, reference=(1.0, 0.0, 0.0)):
    """θ_drape of the warp slice ([−90°, 90°)) and of the weft slice ([0°, 180°)), degrees."""
    p, q = reference_axes(ply, reference)

    def psi(d):
        return np.degrees(np.arctan2(np.einsum("ij,ij->i", d, q), np.einsum("ij,ij->i", d, p)))

    warp = line_angle(psi(ply.warp) - ply.warp_angle)
    weft = np.mod(psi(ply.weft) - ply.warp_angle, 180.0)
    return warp, weft


def write_radioss(path, drape, material_id: int = 1, property_id: int = 1,
                  reference=(1.0, 0.0, 0.0)) -> Path:
    """Write the plies of ``drape`` (orientations.DrapeOrientations) as OpenRadioss blocks."""
    path = Path(path)
    ids = numbering(drape.plies)
    out = [f"# fenicsx-drape export of {drape.scene} at t = {drape.time:.9g} s",
           "# units: mm, N, t (tonne), s; one part, ply and drape per ply; slices warp then weft",
           f"# drape increments relative to the /PLY angle, reference vector V = {tuple(reference)}",
           "/NODE", "#  node_ID                  Xc                  Yc                  Zc"]
    for ply, (nid, _) in zip(drape.plies, ids):
        out += [integer(i, 10) + "".join(real(c, 20) for c in x) for i, x in zip(nid, ply.points)]
    for k, (ply, (nid, eid)) in enumerate(zip(drape.plies, ids), start=1):
        out += [f"/PART/{k}", ply.name[:100], "#  prop_ID    mat_ID",
                integer(property_id, 10) + integer(material_id, 10),
                f"/SH3N/{k}", "#  sh3n_ID   node_ID1  node_ID2  node_ID3"]
        out += [integer(e, 10) + "".join(integer(i, 10) for i in nid[t])
                for e, t in zip(eid, ply.triangles)]
        out += [f"/GRSH3N/PART/{k}", f"{ply.name} elements"[:100], integer(k, 10),
                f"/PLY/{k}", ply.name[:100],
                "#   mat_ID                   t           Delta_phi grsh4n_ID grsh3n_ID   Npt_ply",
                integer(material_id, 10) + real(ply.nominal_thickness, 20)
                + real(ply.warp_angle, 20) + integer(0, 10) + integer(k, 10) + integer(2, 10),
                "#  drape_ID  def_orth", integer(k, 10) + integer(0, 10)]
        warp, weft = drape_increments(ply, reference)
        out += [f"/DRAPE/{k}", f"{ply.name}: warp and weft slices"[:100],
                "#   Entity Entity_ID            Thinning          thetaSlice  MatSlice  nptSlice"]
        for j, e in enumerate(eid):
            thin = real(ply.thinning[j], 20)
            out.append(text("SH3N", 10) + integer(e, 10) + thin + real(warp[j], 20)
                       + integer(material_id, 10) + integer(1, 10))
            out.append(" " * 20 + thin + real(weft[j], 20) + integer(material_id, 10) + integer(1, 10))
    path.write_text("\n".join(out) + "\n")
    return path
