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

Trim polygon (:class:`TrimPolygon`, read by :func:`read_trim` from a DXF outline or a CSV of
x, y rows): the material kept is the set of X with P x(X) inside a simple closed polygon Q
(counter-clockwise, edges q_j + u s_j, u ∈ [0, 1)). In each triangle T the map F_T: X ↦ P x(X)
is affine, so the kept piece T ∩ F_T⁻¹(Q) is a polygon, found exactly, without a level set:

- a mesh edge a–b meets trim edge j where P x_a + t r = q_j + u s_j (r = P(x_b − x_a)):
  t = ((q_j − P x_a) × s_j)/(r × s_j), u = ((q_j − P x_a) × r)/(r × s_j), 0 ≤ t ≤ 1,
  0 ≤ u < 1, at the reference point X_a + t (X_b − X_a) (on Q to round-off once formed);
- a trim vertex q_j inside the formed triangle (barycentric λ ≥ 0 of q_j in P x_{0,1,2}) is
  at the reference point Σ λ_i X_i;
- the piece's boundary, counter-clockwise, is the parts of T's edges whose formed image lies
  inside Q (a node's side from the crossing-number test, flipping at each crossing) and the
  parts of Q's edges inside F_T(T), taken along Q where det F_T > 0 and against it where the
  formed triangle is folded over (det F_T < 0).

Shared edges of neighbouring pieces cancel and the rest chains into loops as for the circle.
Between crossings the pattern is straight (the pre-image of a straight trim edge under an
affine map), and it turns exactly at the pre-images of Q's corners, so an undeformed or
affinely mapped ply gives the polygon's pre-image itself. A trim vertex or edge exactly on a
formed mesh node or edge (general position assumed) is not resolved: the loops then fail to
close (an error says so) or miss that point.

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

from fenicsx_drape.model.outline import (OutlineError, check_outline, points_in_polygon,
                                         read_dxf_outline)
from fenicsx_drape.post.metrics import linear_triangles
from fenicsx_drape.post.reading import ResultError, load_result

__all__ = ["TrimCircle", "TrimPolygon", "read_trim", "read_trim_csv", "flat_pattern",
           "circle_boundary", "polygon_boundary", "boundary_loops", "write_dxf", "write_svg",
           "flat_pattern_result", "loop_area"]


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

    def describe(self) -> str:
        return f"the trim circle r = {self.radius:g} mm about {list(self.centre)}"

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


@dataclass(frozen=True)
class TrimPolygon:
    """Keep the material whose formed xy-projection lies inside a simple closed polygon Q of
    the xy-plane (mm; e.g. the part's edge seen along the punch axis). ``vertices`` (n, 2) are
    checked by model/outline.py's check_outline (at least 3 distinct vertices, no crossing
    edges, non-zero area) and stored counter-clockwise; the last vertex joins the first."""

    vertices: np.ndarray

    def __post_init__(self):
        try:
            Q = check_outline(self.vertices, where="trim polygon")
        except OutlineError as exc:
            raise ValueError(str(exc)) from None
        object.__setattr__(self, "vertices", Q)

    def describe(self) -> str:
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        return (f"the trim polygon of {len(self.vertices)} vertices in "
                f"[{lo[0]:g}, {hi[0]:g}] × [{lo[1]:g}, {hi[1]:g}] mm")


def read_trim_csv(path) -> np.ndarray:
    """Vertices (n, 2) of a trim polygon from a CSV file: one vertex ``x, y`` (mm) per row, in
    order around the polygon (the last joins the first; a last row repeating the first is
    dropped). Blank lines and lines starting with ``#`` are skipped, a first row that is not
    two numbers is taken as a header. Raises ValueError naming the line."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"trim CSV {path}: cannot read it ({exc})") from None
    rows, header_seen = [], False
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            if len(cells) != 2:
                raise ValueError
            rows.append((float(cells[0]), float(cells[1])))
        except ValueError:
            if not rows and not header_seen:
                header_seen = True
                continue
            raise ValueError(f"trim CSV {path}: line {n}: expected 'x, y' (mm), got "
                             f"{line!r}") from None
    if not rows:
        raise ValueError(f"trim CSV {path}: no 'x, y' rows")
    return np.array(rows, dtype=float)


def read_trim(path) -> TrimPolygon:
    """A :class:`TrimPolygon` from a DXF outline (model/outline.py's read_dxf_outline: one
    closed polyline, circle or chain of lines and arcs, mm) or a CSV of x, y rows
    (:func:`read_trim_csv`), chosen by the file's suffix. Raises ValueError."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".dxf":
        try:
            Q = read_dxf_outline(path)
        except OutlineError as exc:
            raise ValueError(f"trim outline: {exc}") from None
    elif suffix in (".csv", ".txt"):
        Q = read_trim_csv(path)
    else:
        raise ValueError(f"trim file {path}: expected a .dxf outline or a .csv of x, y rows")
    try:
        return TrimPolygon(Q)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def loop_area(loop) -> float:
    """Signed area ½ Σ (x_k y_{k+1} − x_{k+1} y_k) of a closed loop (positive if CCW)."""
    p = np.asarray(loop, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def flat_pattern(X, x, cells, trim) -> list:
    """Reference loops ((k, 2) arrays, mm) bounding the material ``trim`` keeps.

    X (n, 2|3) reference and x (n, 2|3) formed node positions, cells (m, 3|6) triangles
    (counter-clockwise in the reference; 6-node triangles are split into their 4 linear ones);
    trim a :class:`TrimCircle` or a :class:`TrimPolygon`. See the module doc for the
    construction."""
    X = np.asarray(X, dtype=float)[:, :2]
    x = np.asarray(x, dtype=float)
    tri, _ = linear_triangles(cells)
    if isinstance(trim, TrimPolygon):
        directed, point = polygon_boundary(X, x, np.asarray(tri), trim)
    else:
        directed, point = circle_boundary(X, x, tri, trim)
    return boundary_loops(directed, point)


def circle_boundary(X, x, tri, trim):
    """Directed boundary edges {(key, key)} of the kept pieces of a level-set trim (the circle)
    and the function key ↦ reference point; keys ("n", node) or ("c", kept, dropped)."""
    keep = trim.level(x) >= 0.0
    crossing = {}  # (kept node, dropped node) -> t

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
            add_edge(directed, poly[k], poly[(k + 1) % len(poly)])
    return directed, point


def add_edge(directed, a, b):
    """Add the directed edge a → b, or cancel it against b → a (shared by two pieces)."""
    if a == b:
        return
    if (b, a) in directed:
        del directed[(b, a)]
    else:
        directed[(a, b)] = True


def boundary_loops(directed, point) -> list:
    """Chain directed edges into closed loops of reference points, largest first."""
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
                raise RuntimeError("flat pattern: the kept region's boundary is not closed "
                                   "(a trim vertex or edge exactly on a formed mesh node or "
                                   "edge?)")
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


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def polygon_boundary(X, x, tri, trim):
    """Directed boundary edges of the kept pieces T ∩ F_T⁻¹(Q) of a polygon trim Q (module doc)
    and the function key ↦ reference point. Keys: ("n", node); ("c", a, b, j) the crossing of
    mesh edge a–b (a < b) with trim edge j; ("p", j, triangle) trim vertex j in a triangle."""
    Q = trim.vertices
    m = len(Q)
    S = np.roll(Q, -1, axis=0) - Q                     # trim edges q_j + u s_j, u ∈ [0, 1)
    y = x[:, :2]
    inside = points_in_polygon(y, Q)
    edges = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]),
                              axis=1), axis=0)
    p0, r = y[edges[:, 0]], y[edges[:, 1]] - y[edges[:, 0]]
    crossings = {}                                     # (a, b) -> [(t, j), ...]
    for j in range(m):
        den = _cross(r, S[j])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = _cross(Q[j] - p0, S[j]) / den
            u = _cross(Q[j] - p0, r) / den
        hit = np.flatnonzero((den != 0.0) & (t >= 0.0) & (t <= 1.0) & (u >= 0.0) & (u < 1.0))
        for e in hit:
            crossings.setdefault((int(edges[e, 0]), int(edges[e, 1])), []).append(
                (float(t[e]), j, float(u[e])))
    for lst in crossings.values():
        lst.sort()
    # trim vertices inside formed triangles: barycentric λ of q_j in (y_0, y_1, y_2)
    y0, y1, y2 = y[tri[:, 0]], y[tri[:, 1]], y[tri[:, 2]]
    det = _cross(y1 - y0, y2 - y0)
    vertex_in = {}                                     # triangle -> [(j, λ), ...]
    for j in range(m):
        with np.errstate(divide="ignore", invalid="ignore"):
            l1 = _cross(Q[j] - y0, y2 - y0) / det
            l2 = _cross(y1 - y0, Q[j] - y0) / det
        l0 = 1.0 - l1 - l2
        for k in np.flatnonzero((det != 0.0) & (l0 >= 0.0) & (l1 >= 0.0) & (l2 >= 0.0)):
            vertex_in.setdefault(int(k), []).append((j, np.array([l0[k], l1[k], l2[k]])))
    bary = {}

    def point(key):
        if key[0] == "n":
            return X[key[1]]
        if key[0] == "c":
            a, b, t = key[1], key[2], crossing_t[key]
            return X[a] + t * (X[b] - X[a])
        return bary[key]

    crossing_t = {("c", a, b, j): t for (a, b), lst in crossings.items() for t, j, _ in lst}
    directed = {}
    for k, t3 in enumerate(tri):
        here = []                                      # (j, u, key) trim points on this triangle
        for e in range(3):
            a, b = int(t3[e]), int(t3[(e + 1) % 3])
            lst = crossings.get((min(a, b), max(a, b)), [])
            keys = [("c", min(a, b), max(a, b), j) for _, j, _ in lst]
            here += [(j, u, kk) for (_, j, u), kk in zip(lst, keys)]
            if a > b:
                keys = keys[::-1]
            chain = [("n", a)] + keys + [("n", b)]
            state = bool(inside[a])                   # inside Q on the sub-interval after a
            for c0, c1 in zip(chain[:-1], chain[1:]):
                if state:
                    add_edge(directed, c0, c1)
                state = not state
        for j, lam in vertex_in.get(k, ()):
            key = ("p", j, k)
            bary[key] = lam @ X[t3]
            here += [(j, 0.0, key), ((j - 1) % m, 1.0, key)]
        if not here:
            continue
        by_edge = {}
        for j, u, key in here:
            by_edge.setdefault(j, []).append((u, key))
        for j, pts in by_edge.items():
            if len(pts) != 2:
                continue                               # touches a corner only
            pts.sort(key=lambda p: p[0])
            a, b = pts[0][1], pts[1][1]
            if det[k] > 0.0:
                add_edge(directed, a, b)
            else:                                      # the map folds this triangle over
                add_edge(directed, b, a)
    return directed, point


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
            raise ResultError(f"ply '{ply['name']}': no material inside {trim.describe()}")
        stem = out / f"{scene}_{ply['name']}_flat"
        if "dxf" in formats:
            paths.append(write_dxf(stem.with_suffix(".dxf"), loops, layer=ply["name"].upper()))
        if "svg" in formats:
            paths.append(write_svg(stem.with_suffix(".svg"), loops))
    return paths
