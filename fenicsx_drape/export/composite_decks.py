r"""Decks of one composite section per element of the user's mesh (composite.py's layup).

The user's mesh is written as given: its node and element numbers, its triangles and
quadrilaterals, in the order of its element numbers. Every element gets one section listing
every sub-ply of the stack bottom to top (ply k's warp, then its weft, each of half the draped
thickness), centred on the element (the mesh is the stack's mid-surface):

- ``.inp`` (Abaqus, CalculiX): per element an ``*ELSET`` ``E<id>``, one ``*ORIENTATION``
  ``E<id>_<PLY>_<WARP|WEFT>`` per sub-ply (two points of a rectangular system with origin 0:
  a = f', local axis 1 along the yarn, b = n_E × f', both in the element plane) and a
  ``*SHELL SECTION, ELSET=E<id>, COMPOSITE`` with one line per sub-ply, thickness,
  integration points, material, orientation. Dialect ``abaqus``: S3 and S4R elements on the
  user's nodes; ``calculix`` (composite shells only on S6 and S8R): the same corners plus
  mid-side nodes at the edge mid-points, numbered after the largest user node number.
- NASTRAN bulk data: ``GRID*`` with the user's ids, ``CTRIA3*`` / ``CQUAD4*`` with PID = EID
  and THETA = 0.0 (the material axis is the edge G1 → G2, projected on the element's plane),
  one ``PCOMP*`` per element whose layer angles THETAᵢ = ψᵢ are measured from that axis
  counter-clockwise about the element normal, Z0 = −T/2 (T the element's laminate
  thickness).
- LS-DYNA: ``*NODE``, one ``*PART`` (pid 1), ``*ELEMENT_SHELL_COMPOSITE`` per element with
  all sub-plies, B = ψᵢ from the edge N1 → N2 (material AOPT = 0), two layers per card;
  triangles as N4 = N3.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fenicsx_drape.export.cards import integer, large_field_card, real

__all__ = ["write_composite_inp", "write_composite_bulk", "write_composite_keyword", "DIALECTS"]

DIALECTS = ("abaqus", "calculix")


def _num(v) -> str:
    return f"{float(v) + 0.0:.15g}"          # + 0.0: no "-0"


def _row(values) -> str:
    return ", ".join(_num(v) for v in values)


def _mid_side_nodes(mesh):
    """Mid-points of the unique edges of the mesh's elements and each element's mid-side node
    indices (edges 1-2, 2-3, 3-1 or 1-2, 2-3, 3-4, 4-1), −1 where absent; indices after the
    corners."""
    c = mesh.corners
    quad = mesh.is_quad
    k = np.where(quad, 4, 3)
    edges, owner, slot = [], [], []
    for j in range(4):
        has = j < k
        a = c[has, j]
        b = np.where(j + 1 < k[has], c[has, (j + 1) % 4], c[has, 0])
        edges.append(np.column_stack([a, b]))
        owner.append(np.flatnonzero(has))
        slot.append(np.full(has.sum(), j))
    edges, owner, slot = np.concatenate(edges), np.concatenate(owner), np.concatenate(slot)
    uniq, inv = np.unique(np.sort(edges, axis=1), axis=0, return_inverse=True)
    mid = 0.5 * (mesh.points[uniq[:, 0]] + mesh.points[uniq[:, 1]])
    local = np.full((c.shape[0], 4), -1, dtype=np.int64)
    local[owner, slot] = mesh.points.shape[0] + inv.ravel()
    return mid, local


def write_composite_inp(path, layup, title: str, dialect: str = "abaqus",
                        material: str = "YARN") -> Path:
    """One composite shell section per element (module doc) as an .inp deck."""
    if dialect not in DIALECTS:
        raise ValueError(f"dialect must be one of {DIALECTS}, got {dialect!r}")
    mesh, path = layup.mesh, Path(path)
    lines = ["*HEADING", f"{title} ({dialect} dialect)",
             "** units: mm, N, t (tonne), s; one composite shell section per element, "
             "sub-plies bottom to top: " + ", ".join(layup.layers)]
    node_ids = np.asarray(mesh.node_ids)
    lines.append("*NODE, NSET=NALL")
    lines += [f"{i}, {_row(x)}" for i, x in zip(node_ids, mesh.points)]
    ids = node_ids
    local = None
    if dialect == "calculix":
        mid, local = _mid_side_nodes(mesh)
        mid_ids = np.arange(node_ids.max() + 1, node_ids.max() + 1 + mid.shape[0])
        lines += [f"{i}, {_row(x)}" for i, x in zip(mid_ids, mid)]
        ids = np.concatenate([node_ids, mid_ids])
    written = layup.written
    quad = mesh.is_quad
    kinds = (("S3", "S4R") if dialect == "abaqus" else ("S6", "S8R"))
    for is_quad, kind in zip((False, True), kinds):
        rows = np.flatnonzero(written & (quad == is_quad))
        if rows.size == 0:
            continue
        lines.append(f"*ELEMENT, TYPE={kind}, ELSET=LAMINATE")
        n = 4 if is_quad else 3
        for r in rows:
            conn = list(mesh.corners[r, :n]) + ([] if local is None else list(local[r, :n]))
            conn = [str(ids[i]) for i in conn]
            head = f"{mesh.element_ids[r]}, "
            if len(conn) > 15:                                  # at most 16 entries a line
                lines += [head + ", ".join(conn[:7]) + ",", ", ".join(conn[7:])]
            else:
                lines.append(head + ", ".join(conn))
    normal = layup.normal
    points = "" if dialect == "calculix" else "3"
    for r in np.flatnonzero(written):
        e = mesh.element_ids[r]
        section = []
        lines += [f"*ELSET, ELSET=E{e}", str(e)]
        for k, label in enumerate(layup.layers):
            if not layup.present[r, k]:
                continue
            a = layup.direction[r, k]
            name = f"E{e}_{label}"
            lines += [f"*ORIENTATION, NAME={name}", _row(np.concatenate([a, np.cross(normal[r], a)]))]
            if dialect == "abaqus":
                lines.append("3, 0.")
            section.append(f"{_num(layup.thickness[r, k])}, {points}, {material}, {name}")
        lines.append(f"*SHELL SECTION, ELSET=E{e}, COMPOSITE")
        lines += section
    path.write_text("\n".join(lines) + "\n")
    return path


def write_composite_bulk(path, layup, title: str, material_id: int = 1) -> Path:
    """One PCOMP per element (module doc) as NASTRAN bulk data."""
    mesh, path = layup.mesh, Path(path)
    out = [f"$ {title}", "$ units: mm, N, t (tonne), s; PCOMP per element (PID = EID), "
           "layers bottom to top: " + ", ".join(layup.layers),
           "$ THETA = 0 on every element: layer angles from the edge G1-G2 about the normal",
           "BEGIN BULK"]
    for i, x in zip(mesh.node_ids, mesh.points):
        out += large_field_card("GRID", [integer(i, 16), "", *(real(c, 16, "E") for c in x)])
    psi = layup.angles()
    for r in np.flatnonzero(layup.written):
        e = mesh.element_ids[r]
        quad = bool(mesh.is_quad[r])
        g = [integer(mesh.node_ids[i], 16) for i in mesh.corners[r, :4 if quad else 3]]
        out += large_field_card("CQUAD4" if quad else "CTRIA3", [integer(e, 16), integer(e, 16), *g,
                                                       real(0.0, 16)])
        keep = np.flatnonzero(layup.present[r])
        total = layup.thickness[r, keep].sum()
        fields = [integer(e, 16), real(-0.5 * total, 16, "E"), real(0.0, 16), "", "",
                  real(0.0, 16), real(0.0, 16), ""]
        for k in keep:
            fields += [integer(material_id, 16), real(layup.thickness[r, k], 16, "E"),
                       real(psi[r, k], 16, "E"), "YES"]
        out += large_field_card("PCOMP", fields)
    out.append("ENDDATA")
    path.write_text("\n".join(out) + "\n")
    return path


def write_composite_keyword(path, layup, title: str, material_id: int = 1) -> Path:
    """One *ELEMENT_SHELL_COMPOSITE layup per element (module doc) as an LS-DYNA .k file."""
    mesh, path = layup.mesh, Path(path)
    out = ["*KEYWORD", "*TITLE", title[:80],
           "$ units: mm, N, t (tonne), s; layers bottom to top: " + ", ".join(layup.layers),
           "*PART", "laminate", "$#     pid     secid       mid",
           integer(1, 10) + integer(1, 10) + integer(material_id, 10),
           "*NODE", "$#   nid               x               y               z"]
    out += [integer(i, 8) + "".join(real(c, 16) for c in x) for i, x in zip(mesh.node_ids, mesh.points)]
    out += ["*ELEMENT_SHELL_COMPOSITE", "$ eid pid n1 n2 n3 n4 / (mid thick b _) two layers a card"]
    psi = layup.angles()
    for r in np.flatnonzero(layup.written):
        c = mesh.corners[r]
        n = [mesh.node_ids[i] for i in (c if c[3] >= 0 else (*c[:3], c[2]))]
        out.append(integer(mesh.element_ids[r], 8) + integer(1, 8) + "".join(integer(i, 8) for i in n))
        layers = [integer(material_id, 10) + real(layup.thickness[r, k], 10) + real(psi[r, k], 10, pad=0)
                  for k in np.flatnonzero(layup.present[r])]
        for k in range(0, len(layers), 2):
            out.append((" " * 10).join(layers[k:k + 2]))
    out.append("*END")
    path.write_text("\n".join(out) + "\n")
    return path
