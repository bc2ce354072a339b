r"""Flat patterns: the reference outline of the material a trim curve keeps on the formed part,
written as DXF and SVG.

Trim description (:class:`TrimCircle`): the material kept is the set of reference points X whose
formed position x(X), projected on the xy-plane, lies in the disc |P x(X) − c| ≤ R (c the
centre, e.g. the punch axis, R the trim radius; P the projection (x, y, z) ↦ (x, y)). The
flat pattern is the boundary of that set in reference coordinates — what to cut from the flat
fabric so that, once formed, it ends on the trim line.

On a mesh of linear triangles x(X) is linear in each triangle, so the kept part of a triangle
is bounded by its edges and by the curve φ(X) = R² − |P x(X) − c|² = 0. A node is kept if
φ ≥ 0; on an edge from a kept node a to a dropped node b the crossing X(t) = X_a + t (X_b − X_a)
solves, with d = P(x_b − x_a) and w = P x_a − c,

    |w + t d|² = R²   ⇔   t = (−w·d + √((w·d)² − |d|²(|w|² − R²))) / |d|²  ∈ [0, 1),

exactly (the crossing lies on the trim curve's pre-image to round-off). Each triangle keeps the
polygon of its kept nodes and crossings; the flat pattern is the boundary of their union, as
closed loops (counter-clockwise outer loops, clockwise holes), the largest first. Between two
crossings the pattern is a chord of the pre-image curve; where the disc reaches past the ply the
pattern follows the ply's own edge. Trim curves that pass between the nodes of an edge whose
two nodes are both dropped are not seen (resolution: the mesh step).

DXF (:func:`write_dxf`): a minimal AutoCAD R12 ASCII file (group code, value on alternate lines):
a HEADER with $ACADVER AC1009 and $INSUNITS 4 (mm), an ENTITIES section with one closed POLYLINE
(66 = 1 vertices follow, 70 = 1 closed) of VERTEX entities per loop, SEQEND, EOF. Coordinates are
written with Python's shortest round-trip repr, so a reader gets the same doubles.
SVG (:func:`write_svg`): one ``<path>`` per loop, user unit 1 mm (width/height in mm), the y axis
flipped (SVG's y points down), so the point (x, y) is written at (x, −y) and the picture is the
pattern seen from +z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fenicsx_drape.post.metrics import linear_triangles
from fenicsx_drape.post.reading import ResultError, load_result

__all__ = ["TrimCircle", "flat_pattern", "write_dxf", "write_svg", "flat_pattern_result",
           "loop_area"]


@dataclass(frozen=True)
class TrimCircle:
    """Keep the material whose formed xy-projection lies in |(x, y) − centre| ≤ radius (mm)."""

    radius: float
    centre: tuple = (0.0, 0.0)

    def __post_init__(self):
        if not (math.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f"trim radius must be a positive number (mm), got {self.radius!r}")
        if len(self.centre) != 2 or not all(math.isfinite(c) for c in self.centre):
            raise ValueError(f"trim centre must be (x, y) (mm), got {self.centre!r}")

    def level(self, x):
        """φ = R² − |P x − c|² at formed positions x (n, 2 or 3): ≥ 0 inside."""
        w = np.asarray(x, dtype=float)[:, :2] - np.asarray(self.centre, dtype=float)
        return self.radius ** 2 - np.sum(w * w, axis=1)

    def crossing(self, xa, xb):
        """t ∈ [0, 1] with |P(x_a + t (x_b − x_a)) − c| = R, x_a inside and x_b outside."""
        d = np.asarray(xb, float)[:2] - np.asarray(xa, float)[:2]
        w = np.asarray(xa, float)[:2] - np.asarray(self.centre, float)
        dd, wd = float(d @ d), float(w @ d)
        disc = max(wd * wd - dd * (float(w @ w) - self.radius ** 2), 0.0)
        return min(max((-wd + math.sqrt(disc)) / dd, 0.0), 1.0)


def loop_area(loop) -> float:
    """Signed area ½ Σ (x_k y_{k+1} − x_{k+1} y_k) of a closed loop (positive if CCW)."""
    p = np.asarray(loop, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def flat_pattern(X, x, cells, trim) -> list:
    """Reference loops ((k, 2) arrays, mm) bounding the material ``trim`` keeps.

    X (n, 2|3) reference and x (n, 2|3) formed node positions, cells (m, 3|6) triangles
    (counter-clockwise in the reference; 6-node triangles are split into their 4 linear ones);
    trim a :class:`TrimCircle`. See the module doc for the construction."""
    X = np.asarray(X, dtype=float)[:, :2]
    x = np.asarray(x, dtype=float)
    tri, _ = linear_triangles(cells)
    keep = trim.level(x) >= 0.0
    crossing = {}  # (kept node, dropped node) -> vertex key

    def point(key):
        if key[0] == "n":
            return X[key[1]]
        a, b = key[1], key[2]
        t = crossing[(a, b)]
        return X[a] + t * (X[b] - X[a])

    directed = {}
    for t3 in tri:
        if not keep[t3].any():
            continue
        poly = []
        for k in range(3):
            a, b = int(t3[k]), int(t3[(k + 1) % 3])
            if keep[a]:
                poly.append(("n", a))
            if keep[a] != keep[b]:
                i, o = (a, b) if keep[a] else (b, a)
                if (i, o) not in crossing:
                    crossing[(i, o)] = trim.crossing(x[i], x[o])
                poly.append(("c", i, o))
        for k in range(len(poly)):
            e = (poly[k], poly[(k + 1) % len(poly)])
            rev = (e[1], e[0])
            if rev in directed:
                del directed[rev]
            else:
                directed[e] = True
    nxt = {}
    for a, b in directed:
        nxt.setdefault(a, []).append(b)
    loops = []
    while nxt:
        start = next(iter(nxt))
        loop, v = [start], start
        while True:
            w = nxt[v].pop()
            if not nxt[v]:
                del nxt[v]
            if w == start:
                break
            loop.append(w)
            v = w
            if v not in nxt:
                raise RuntimeError("flat pattern: the kept region's boundary is not closed")
        pts = np.array([point(k) for k in loop])
        keepv = np.ones(len(pts), dtype=bool)
        keepv[1:] = np.any(pts[1:] != pts[:-1], axis=1)
        pts = pts[keepv]
        if len(pts) > 1 and np.all(pts[-1] == pts[0]):
            pts = pts[:-1]
        if len(pts) >= 3:
            loops.append(pts)
    loops.sort(key=lambda p: -abs(loop_area(p)))
    return loops


def _fmt(v) -> str:
    return repr(float(v))


def write_dxf(path, loops, layer="FLAT_PATTERN") -> Path:
    """Closed polylines of (x, y) loops (mm) as a minimal R12 ASCII DXF (module doc)."""
    out = ["0", "SECTION", "2", "HEADER", "9", "$ACADVER", "1", "AC1009",
           "9", "$INSUNITS", "70", "4", "0", "ENDSEC", "0", "SECTION", "2", "ENTITIES"]
    for loop in loops:
        out += ["0", "POLYLINE", "8", layer, "66", "1", "10", "0.0", "20", "0.0", "30", "0.0",
                "70", "1"]
        for x, y in np.asarray(loop, dtype=float)[:, :2]:
            out += ["0", "VERTEX", "8", layer, "10", _fmt(x), "20", _fmt(y), "30", "0.0"]
        out += ["0", "SEQEND", "8", layer]
    out += ["0", "ENDSEC", "0", "EOF"]
    path = Path(path)
    path.write_text("\n".join(out) + "\n", encoding="ascii")
    return path


def write_svg(path, loops, stroke_width=0.25) -> Path:
    """Loops (mm) as SVG paths, 1 user unit = 1 mm, (x, y) written at (x, −y) (module doc)."""
    pts = np.vstack([np.asarray(p, dtype=float)[:, :2] for p in loops])
    margin = 2.0 * stroke_width
    xmin, ymin = pts.min(axis=0) - margin
    xmax, ymax = pts.max(axis=0) + margin
    w, h = xmax - xmin, ymax - ymin
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:.6g}mm" height="{h:.6g}mm" '
             f'viewBox="{_fmt(xmin)} {_fmt(-ymax)} {_fmt(w)} {_fmt(h)}">']
    for loop in loops:
        p = np.asarray(loop, dtype=float)[:, :2]
        d = "M " + " L ".join(f"{_fmt(a)},{_fmt(-b)}" for a, b in p) + " Z"
        lines.append(f'  <path d="{d}" fill="none" stroke="black" '
                     f'stroke-width="{stroke_width:g}"/>')
    lines.append("</svg>")
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def flat_pattern_result(result_dir, trim, output=None, frame=-1, formats=("dxf", "svg"),
                        plies=None) -> list:
    """Flat pattern of every ply (or those named in ``plies``) of a finished run at ``frame``
    (default the last), written to ``output`` (default RESULT_DIR/export) as
    ``SCENE_PLY_flat.dxf`` and ``.svg``. Returns the written paths."""
    res = load_result(result_dir, frame)
    out = Path(output) if output is not None else Path(result_dir) / "export"
    out.mkdir(parents=True, exist_ok=True)
    scene = res["results"].get("scene") or Path(result_dir).name
    scene = Path(str(scene)).stem
    paths = []
    names = [p["name"] for p in res["plies"]]
    for want in plies or ():
        if want not in names:
            raise ResultError(f"{result_dir}: no ply {want!r} (plies: {', '.join(names)})")
    for ply in res["plies"]:
        if plies and ply["name"] not in plies:
            continue
        loops = flat_pattern(ply["X"], ply["x"], ply["cells"], trim)
        if not loops:
            raise ResultError(f"ply '{ply['name']}': no material inside the trim circle "
                              f"r = {trim.radius:g} mm about {list(trim.centre)}")
        stem = out / f"{scene}_{ply['name']}_flat"
        if "dxf" in formats:
            paths.append(write_dxf(stem.with_suffix(".dxf"), loops, layer=ply["name"].upper()))
        if "svg" in formats:
            paths.append(write_svg(stem.with_suffix(".svg"), loops))
    return paths
