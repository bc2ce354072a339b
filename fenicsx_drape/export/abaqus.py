r"""Abaqus / CalculiX input deck (``.inp``): mesh, element sets, orientations, composite sections.

Every ply is an element set (its name in upper case) of shell elements on its own draped mesh
(the plies of a drape have non-matching meshes; the nodes are at each ply's mid-surface). A
woven ply is a composite shell of two layers of half its draped thickness t = t₀ A₀/A, the
warp layer first (bottom, along −n), then the weft layer; each layer has its own local system
given by ``*ORIENTATION`` as two points of a rectangular system with origin 0:

    a = f   (the layer's yarn direction: local 1 axis),   b = n × f   (in the local 1-2 plane),

n the element normal (x₂ − x₁) × (x₃ − x₁). Both vectors lie in the plane of the element, so
the projection onto the shell that Abaqus and CalculiX apply leaves them unchanged. The deck
names one material for all layers (``material``, default ``YARN``: a unidirectional yarn
material, axis 1 along the yarn); its ``*MATERIAL`` block and the step are the user's.

Two dialects, since the solvers read orientations on shells differently:

``abaqus``: S3 elements; per ply and layer one ``*ORIENTATION`` whose data line names an
    element ``*DISTRIBUTION`` (table COORD3D, COORD3D: a then b per element), and the draped
    thickness per element through a LENGTH distribution named by ``SHELL THICKNESS=`` of the
    ply's ``*SHELL SECTION, COMPOSITE`` (the layer thicknesses t₀/2 are scaled with it).
``calculix``: CalculiX reads ``*DISTRIBUTION`` only with ``*SOLID SECTION`` and composite
    shells only on S6 and S8R elements: S6 elements (mid-side nodes at the edge mid-points,
    straight edges: the same surface as the linear triangle), and per element an element set
    ``<PLY>_E<id>``, two orientations ``<PLY>_WARP_<id>``, ``<PLY>_WEFT_<id>`` and its own
    ``*SHELL SECTION, COMPOSITE`` with the layer thicknesses t/2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fenicsx_drape.export.orientations import keyword_name, numbering

__all__ = ["write_inp", "DIALECTS", "layer_axes"]

DIALECTS = ("abaqus", "calculix")


def _num(v) -> str:
    return f"{float(v):.15g}"


def _row(values) -> str:
    return ", ".join(_num(v) for v in values)


def layer_axes(ply):
    """Local systems of the two layers, (a, b) per element: warp (f₁, n × f₁), weft (f₂, n × f₂)."""
    return [(ply.warp, np.cross(ply.normal, ply.warp)), (ply.weft, np.cross(ply.normal, ply.weft))]


def _mid_side_nodes(points, triangles):
    """Mid-points of the unique edges of a triangle mesh, S6 connectivity (Abaqus order:
    corners 1, 2, 3, then the mid-side nodes of edges 1-2, 2-3, 3-1) in local node indices."""
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    mid = 0.5 * (points[uniq[:, 0]] + points[uniq[:, 1]])
    m = triangles.shape[0]
    local = points.shape[0] + inv.reshape(3, m).T          # indices after the corner nodes
    return mid, np.column_stack([triangles, local])


def write_inp(path, drape, dialect: str = "abaqus", material: str = "YARN") -> Path:
    """Write the draped plies of ``drape`` (orientations.DrapeOrientations) as an .inp deck."""
    if dialect not in DIALECTS:
        raise ValueError(f"dialect must be one of {DIALECTS}, got {dialect!r}")
    path = Path(path)
    lines = ["*HEADING",
             f"fenicsx-drape export of {drape.scene} at t = {drape.time:.9g} s ({dialect} dialect)",
             "** units: mm, N, t (tonne), s; one composite shell per ply, layers warp then weft"]
    if dialect == "abaqus":
        lines += ["*DISTRIBUTION TABLE, NAME=DRAPE_AXES", "COORD3D, COORD3D",
                  "*DISTRIBUTION TABLE, NAME=DRAPE_THICKNESS", "LENGTH"]
    ids = numbering(drape.plies)
    next_node = sum(p.points.shape[0] for p in drape.plies) + 1
    nodes, blocks = [], []
    for ply, (nid, eid) in zip(drape.plies, ids):
        nodes += [f"{i}, {_row(x)}" for i, x in zip(nid, ply.points)]
        if dialect == "calculix":
            mid, conn = _mid_side_nodes(ply.points, ply.triangles)
            mid_ids = np.arange(next_node, next_node + mid.shape[0])
            next_node += mid.shape[0]
            blocks.append((mid_ids, mid, np.concatenate([nid, mid_ids])[conn]))
        else:
            blocks.append((None, None, nid[ply.triangles]))
    lines.append("*NODE, NSET=NALL")
    lines += nodes
    for mid_ids, mid, _ in blocks:
        if mid_ids is not None:
            lines += [f"{i}, {_row(x)}" for i, x in zip(mid_ids, mid)]
    for ply, (nid, eid), (mid_ids, _, conn) in zip(drape.plies, ids, blocks):
        name = keyword_name(ply.name)
        lines.append(f"** ply {ply.name}: {ply.n_elements} elements, nominal thickness "
                     f"{_num(ply.nominal_thickness)} mm, reference warp angle {_num(ply.warp_angle)} deg")
        lines += [f"*NSET, NSET=N_{name}, GENERATE", f"{nid[0]}, {nid[-1]}, 1"]
        if mid_ids is not None:
            lines += [f"*NSET, NSET=N_{name}, GENERATE", f"{mid_ids[0]}, {mid_ids[-1]}, 1"]
        lines.append(f"*ELEMENT, TYPE={'S6' if dialect == 'calculix' else 'S3'}, ELSET={name}")
        lines += [f"{e}, " + ", ".join(str(k) for k in c) for e, c in zip(eid, conn)]
        axes = layer_axes(ply)
        if dialect == "abaqus":
            lines += _abaqus_sections(name, eid, ply, axes, material)
        else:
            lines += _calculix_sections(name, eid, ply, axes, material)
    path.write_text("\n".join(lines) + "\n")
    return path


def _abaqus_sections(name, eid, ply, axes, material):
    out = []
    for layer, (a, b) in zip(("WARP", "WEFT"), axes):
        dist = f"{name}_{layer}_AXES"
        out.append(f"*DISTRIBUTION, NAME={dist}, LOCATION=ELEMENT, TABLE=DRAPE_AXES")
        out.append(", " + _row([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
        out += [f"{e}, {_row(np.concatenate([ai, bi]))}" for e, ai, bi in zip(eid, a, b)]
        out.append(f"*ORIENTATION, NAME={name}_{layer}, SYSTEM=RECTANGULAR")
        out.append(dist)
        out.append("3, 0.")
    out.append(f"*DISTRIBUTION, NAME={name}_THICKNESS, LOCATION=ELEMENT, TABLE=DRAPE_THICKNESS")
    out.append(f", {_num(ply.nominal_thickness)}")
    out += [f"{e}, {_num(t)}" for e, t in zip(eid, ply.thickness)]
    out.append(f"*SHELL SECTION, ELSET={name}, COMPOSITE, SHELL THICKNESS={name}_THICKNESS")
    half = 0.5 * ply.nominal_thickness
    out += [f"{_num(half)}, 3, {material}, {name}_{layer}" for layer in ("WARP", "WEFT")]
    return out


def _calculix_sections(name, eid, ply, axes, material):
    out = []
    (aw, bw), (af, bf) = axes
    for k, e in enumerate(eid):
        half = _num(0.5 * ply.thickness[k])
        out += [f"*ELSET, ELSET={name}_E{e}", str(e),
                f"*ORIENTATION, NAME={name}_WARP_{e}", _row(np.concatenate([aw[k], bw[k]])),
                f"*ORIENTATION, NAME={name}_WEFT_{e}", _row(np.concatenate([af[k], bf[k]])),
                f"*SHELL SECTION, ELSET={name}_E{e}, COMPOSITE",
                f"{half}, , {material}, {name}_WARP_{e}",
                f"{half}, , {material}, {name}_WEFT_{e}"]
    return out
