#!/usr/bin/env python3
"""Parametric gmsh tooling of the hemisphere forming scene (docs/method.md §7): punch, die, holder.

    .venv/bin/python meshes/hemisphere_tooling.py --out results/tooling [--size 4] [--punch-radius …]

Builds the three rigid tools as OpenCASCADE solids, meshes their boundary surfaces with
triangles (target ``--size`` on the curved, working surfaces, ``--coarse-size`` where the tool
is flat and far from the fabric), orients every surface so that its normals point **out of the
tool material** (toward the fabric) and writes ``punch.msh``, ``die.msh``, ``holder.msh`` (gmsh
MSH 4.1, one physical surface group each) and ``tooling.json`` (every dimension, derived ones
included) into ``--out``.

Layout (z up, mm): die top at z = die_top (0), the stack of n_plies × ply_thickness on it, the
blank holder's bottom on the stack top, the punch tip punch_gap above the stack top, its
hemispherical head pointing down; the punch is pushed down (−z) by ``stroke`` through the
holder and die openings. The solids are those of
:class:`fenicsx_drape.tools.hemisphere.HemisphereTooling` (same dimensions, same defaults), so
``analytic_tools(params)`` — exact signed distances, the default for the scene — and the
meshes describe the same tools; the meshes are the optional closest-point path
(``fenicsx_drape.tools.meshed.MeshedTool``), written in the tools' initial positions.

Defaults: punch radius 75 (the 75 mm stroke draws a full hemisphere), shank 100; die opening
radius = 75 + 4 × 1.3 (stack) + 2 (clearance) = 82.2, fillet 10, thickness 100, outer radius
230 (covers the 300 × 300 blank's corners at r = 212 mm; the brief's "320 mm die" as a square
would not be a solid of revolution, and as a diameter would not carry the corners);
holder inner radius = opening + fillet + 2 = 94.2, outer 220, thickness 20.
Both gmsh 4.8 (Debian 12) and 4.13 (Debian 13) are supported.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path

import numpy as np

try:
    from fenicsx_drape.tools.hemisphere import HemisphereTooling
    from fenicsx_drape.tools.meshed import MeshedTool
except ImportError:  # run from a checkout without the editable install
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from fenicsx_drape.tools.hemisphere import HemisphereTooling
    from fenicsx_drape.tools.meshed import MeshedTool

__all__ = ["HemisphereTooling", "analytic_tools", "build_tooling", "meshed_tools", "main"]

TOOLS = ("punch", "die", "holder")


def analytic_tools(params: HemisphereTooling | None = None):
    """(Punch, Die, BlankHolder): the exact primitives for these dimensions, initial positions."""
    return (params or HemisphereTooling()).tools()


def meshed_tools(paths: dict):
    """(MeshedTool punch, die, holder) from the files written by :func:`build_tooling`."""
    return tuple(MeshedTool.from_file(paths[k], name=k) for k in TOOLS)


# ------------------------------------------------------------------------------------- gmsh
def _occ_solid(gmsh, which, p: HemisphereTooling):
    """Create the OCC volume of one tool; return its volume tags (one expected) and the radius
    beyond which model points get the coarse size (the outer rims, far from the fabric)."""
    occ = gmsh.model.occ
    two_pi = 2.0 * math.pi
    if which == "punch":
        R, L, z0 = p.punch_radius, p.punch_shank, p.punch_tip
        head = occ.addSphere(0.0, 0.0, z0 + R, R, -1, -0.5 * math.pi, 0.0, two_pi)
        shank = occ.addCylinder(0.0, 0.0, z0 + R, 0.0, 0.0, L, R)
        out, _ = occ.fuse([(3, head)], [(3, shank)])
        return [t for d, t in out if d == 3], math.inf
    if which == "die":
        Ro, rf, Rout = p.opening_radius, p.die_fillet_radius, p.die_outer_radius
        zt, zb = p.die_top, p.die_top - p.die_thickness
        pts = [occ.addPoint(x, 0.0, z) for x, z in
               ((Ro, zb), (Rout, zb), (Rout, zt), (Ro + rf, zt), (Ro, zt - rf))]
        centre = occ.addPoint(Ro + rf, 0.0, zt - rf)
        curves = [occ.addLine(pts[0], pts[1]), occ.addLine(pts[1], pts[2]),
                  occ.addLine(pts[2], pts[3]), occ.addCircleArc(pts[3], centre, pts[4]),
                  occ.addLine(pts[4], pts[0])]
        face = occ.addPlaneSurface([occ.addCurveLoop(curves)])
        out = occ.revolve([(2, face)], 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, two_pi)
        occ.remove([(0, centre)])
        return [t for d, t in out if d == 3], Rout - 1e-6 * Rout
    Ri, Ro, T, zb = p.holder_inner, p.holder_outer_radius, p.holder_thickness, p.holder_bottom
    rf = p.holder_fillet_radius
    # the meridian profile revolved, as the die: bottom, outer side, top, inner side, fillet
    corner = [(Ri, zb)] if rf <= 0.0 else [(Ri, zb + rf), (Ri + rf, zb)]
    pts = [occ.addPoint(x, 0.0, z) for x, z in [(Ri + rf, zb) if rf > 0.0 else (Ri, zb),
                                                (Ro, zb), (Ro, zb + T), (Ri, zb + T)]
           + corner[:-1]]
    curves = [occ.addLine(pts[0], pts[1]), occ.addLine(pts[1], pts[2]),
              occ.addLine(pts[2], pts[3])]
    if rf > 0.0:
        centre = occ.addPoint(Ri + rf, 0.0, zb + rf)
        curves += [occ.addLine(pts[3], pts[4]), occ.addCircleArc(pts[4], centre, pts[0])]
    else:
        curves += [occ.addLine(pts[3], pts[0])]
    face = occ.addPlaneSurface([occ.addCurveLoop(curves)])
    out = occ.revolve([(2, face)], 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, two_pi)
    if rf > 0.0:
        occ.remove([(0, centre)])
    return [t for d, t in out if d == 3], Ro - 1e-6 * Ro


def _mesh_tool(gmsh, which, p, tool, size, coarse, path):
    """Build, orient, mesh and write one tool; returns (n_triangles, worst normal angle °)."""
    gmsh.model.add(f"hemisphere_{which}")
    try:
        vols, r_coarse = _occ_solid(gmsh, which, p)
        gmsh.model.occ.synchronize()
        if len(vols) != 1:
            raise RuntimeError(f"{which}: OCC produced {len(vols)} volumes instead of one")
        surfaces = [t for d, t in gmsh.model.getBoundary([(3, vols[0])], oriented=False) if d == 2]
        for _, tag in gmsh.model.getEntities(0):
            x, y, _ = gmsh.model.getValue(0, tag, [])
            h = coarse if math.hypot(x, y) >= r_coarse else size
            gmsh.model.mesh.setSize([(0, tag)], h)
        # orient each surface by the analytic outward normal at its parametric centre
        rev = {s: False for s in surfaces}      # setReverse has no getter in gmsh 4.8
        for s in surfaces:
            lo, hi = gmsh.model.getParametrizationBounds(2, s)
            uv = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])]
            xyz = np.asarray(gmsh.model.getValue(2, s, uv)).reshape(1, 3)
            ns = np.asarray(gmsh.model.getNormal(s, uv))
            _, na, _ = tool.gap(xyz)
            if float(ns @ na[0]) < 0.0:
                gmsh.model.mesh.setReverse(2, s)
                rev[s] = True
        gmsh.model.addPhysicalGroup(2, surfaces, 1)
        gmsh.model.setPhysicalName(2, 1, which)
        for attempt in range(2):
            gmsh.model.mesh.generate(2)
            V, T, ent = _surface_mesh(gmsh, surfaces)
            a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
            fn = np.cross(b - a, c - a)
            fn /= np.linalg.norm(fn, axis=1)[:, None]
            _, na, _ = tool.gap((a + b + c) / 3.0)
            dots = np.einsum("ij,ij->i", fn, na)
            wrong = sorted({int(e) for e in ent[dots < 0.0]})
            if not wrong:
                break
            if attempt == 1:
                raise RuntimeError(f"{which}: surfaces {wrong} keep inward normals")
            for s in wrong:   # the natural orientation was not the parametric normal's: swap
                rev[s] = not rev[s]
                gmsh.model.mesh.setReverse(2, s, rev[s])
            gmsh.model.mesh.clear()
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.option.setNumber("Mesh.Binary", 0)
        gmsh.write(str(path))
        return len(T), float(np.degrees(np.arccos(np.clip(dots.min(), -1.0, 1.0))))
    finally:
        gmsh.model.remove()


def _surface_mesh(gmsh, surfaces):
    tags, xyz, _ = gmsh.model.mesh.getNodes()
    tags = np.asarray(tags, dtype=np.int64)
    lookup = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    lookup[tags] = np.arange(tags.size)
    tris, ent = [], []
    for s in surfaces:
        _, nodes = gmsh.model.mesh.getElementsByType(2, s)
        t = lookup[np.asarray(nodes, dtype=np.int64).reshape(-1, 3)]
        tris.append(t)
        ent.append(np.full(len(t), s))
    return np.asarray(xyz, dtype=float).reshape(-1, 3), np.concatenate(tris), np.concatenate(ent)


def build_tooling(params: HemisphereTooling | None = None, out_dir="results/tooling",
                  size: float = 4.0, coarse_size: float | None = None, verbose: bool = False,
                  which=TOOLS):
    """Mesh punch, die and holder and write ``punch.msh``, ``die.msh``, ``holder.msh`` and
    ``tooling.json`` into ``out_dir``. ``size``: target triangle size (mm) on the curved,
    working surfaces (the chordal error on a radius ρ is ≈ size²/(8ρ): 0.05 mm on the 10 mm
    fillet at size 2); ``coarse_size`` (default max(4 size, 20)) at the die's and holder's outer
    rims; ``which``: a subset of the tools to mesh. Returns {"punch": path, "die": path,
    "holder": path, "params": path}."""
    from fenicsx_drape.model.plies import gmsh_session

    p = params or HemisphereTooling()
    size = float(size)
    if not (math.isfinite(size) and size > 0.0):
        raise ValueError(f"mesh size must be a positive length in mm, got {size!r}")
    coarse = float(coarse_size) if coarse_size is not None else max(4.0 * size, 20.0)
    if not coarse >= size:
        raise ValueError(f"coarse size {coarse} must be >= size {size}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    which = tuple(which)
    unknown = [w for w in which if w not in TOOLS]
    if unknown:
        raise ValueError(f"unknown tool(s) {unknown}: choose from {TOOLS}")
    tools = dict(zip(TOOLS, p.tools()))
    options = ("Mesh.CharacteristicLengthMin", "Mesh.CharacteristicLengthMax",
               "Mesh.CharacteristicLengthFromPoints", "Mesh.CharacteristicLengthExtendFromBoundary",
               "Mesh.CharacteristicLengthFromCurvature", "Mesh.MshFileVersion", "Mesh.Binary",
               "Mesh.SaveAll")
    paths, info = {}, {}
    with gmsh_session(options, terminal=verbose) as gmsh:
        gmsh.option.setNumber("Mesh.CharacteristicLengthMin", 0.0)
        gmsh.option.setNumber("Mesh.CharacteristicLengthMax", coarse)
        gmsh.option.setNumber("Mesh.CharacteristicLengthFromPoints", 1)
        gmsh.option.setNumber("Mesh.CharacteristicLengthExtendFromBoundary", 1)
        gmsh.option.setNumber("Mesh.CharacteristicLengthFromCurvature", 0)
        gmsh.option.setNumber("Mesh.SaveAll", 0)
        for w in which:
            path = out / f"{w}.msh"
            ntri, worst = _mesh_tool(gmsh, w, p, tools[w], size, coarse, path)
            paths[w] = str(path)
            info[w] = {"triangles": ntri, "max_normal_deviation_deg": worst}
    record = dataclasses.asdict(p)
    record.update(stack_thickness=p.stack_thickness, die_opening_radius=p.opening_radius,
                  holder_inner_radius=p.holder_inner, punch_tip=p.punch_tip,
                  holder_bottom=p.holder_bottom, stack_top=p.stack_top,
                  ply_z=[p.ply_z(k) for k in range(int(p.n_plies))],
                  mesh={"size": size, "coarse_size": coarse, **info})
    jpath = out / "tooling.json"
    tmp = jpath.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    os.replace(tmp, jpath)
    paths["params"] = str(jpath)
    return paths


# ------------------------------------------------------------------------------------- CLI
def _parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--size", type=float, default=4.0,
                    help="triangle size on the working surfaces, mm")
    ap.add_argument("--coarse-size", type=float, default=None,
                    help="triangle size at the outer rims, mm (default max(4 size, 20))")
    ap.add_argument("--verbose", action="store_true", help="gmsh messages on the terminal")
    for f in dataclasses.fields(HemisphereTooling):
        typ = int if f.name == "n_plies" else float
        note = " (derived when omitted)" if f.default is None else ""
        ap.add_argument("--" + f.name.replace("_", "-"), dest=f.name, type=typ, default=f.default,
                        help=f.name.replace("_", " ") + (", mm" if typ is float else "") + note)
    return ap


def main(argv=None):
    args = _parser().parse_args(argv)
    kw = {f.name: getattr(args, f.name) for f in dataclasses.fields(HemisphereTooling)}
    try:
        params = HemisphereTooling(**kw)
    except ValueError as exc:
        print(f"hemisphere_tooling: {exc}", file=sys.stderr)
        return 2
    paths = build_tooling(params, args.out, args.size, args.coarse_size, args.verbose)
    rec = json.loads(Path(paths["params"]).read_text())
    for k in TOOLS:
        m = rec["mesh"][k]
        print(f"{k:6s} {paths[k]}  {m['triangles']} triangles, normals within "
              f"{m['max_normal_deviation_deg']:.2f}° of the analytic tool")
    print(f"params {paths['params']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
