"""Ply meshes: fibre-aligned triangle lattices, gmsh unstructured meshes, mesh checks.

Pure numpy / scipy / gmsh; no dolfinx and no MPI here (the caller builds the meshes on one
rank and distributes them). Every function returns or takes

    points : (N, 2) float64  reference coordinates (mm) of the nodes
    cells  : (M, 3) int64    node indices of the triangles, counter-clockwise (positive area)

Why aligned lattices (docs/method.md §5): with C11/C22 >> C12, a P1/P2 triangle whose edges do
not follow the yarns locks in in-plane shear, whereas a lattice whose two edge families are
the warp and the weft is a pin-jointed net that shears freely. `aligned_lattice` builds such
a lattice for a rectangular ply; `fibre_alignment` measures how far a mesh is from it.

Conventions: the ply is the rectangle R = [x0, x0 + Lx] × [y0, y0 + Ly] with origin
(x0, y0) its lower-left corner; the warp direction is a1 = (cos θ, sin θ) and the weft
a2 = (−sin θ, cos θ) (weft at θ + 90°), θ = warp_angle_deg.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from fractions import Fraction

import numpy as np

from fenicsx_drape.model.yarn_lines import unheld_cells, yarn_lines

__all__ = [
    "aligned_lattice",
    "drop_corner_quarters",
    "unstructured_mesh",
    "mesh_quality",
    "min_altitude",
    "fibre_alignment",
    "triangle_areas",
    "lattice_frame",
    "polygon_area",
    "ear_clip",
    "simple_loops",
]

#: general angles: side points closer than this fraction of the yarn step are merged, and
#: interior lattice nodes this close to a side move onto a boundary vertex (0.3 gave a
#: smallest altitude of ≈ 0.07–0.1 s over random angles, 0.4 gives ≈ 0.12–0.16 s).
MERGE_FRACTION = 0.4
#: accepted range of the 45° node step h relative to s/√2 when searching a step that fits
#: both sides of the ply exactly.
H45_RANGE = (0.8, 1.2)

_ALIGN_TOL = 1e-8  # rad, tolerance of `fibre_alignment`


# ----------------------------------------------------------------------------- input checks

def _check_finite(name, value):
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def _check_rectangle(size, origin):
    try:
        size = np.asarray(size, dtype=float).reshape(-1)
        origin = np.asarray(origin, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"ply size and origin must be pairs of numbers ({exc})") from None
    if size.shape != (2,):
        raise ValueError(f"ply size must be [Lx, Ly], got {size.tolist()}")
    if origin.shape != (2,):
        raise ValueError(f"ply origin must be [x0, y0], got {origin.tolist()}")
    _check_finite("ply size", size)
    _check_finite("ply origin", origin)
    if np.any(size <= 0.0):
        raise ValueError(f"ply size must be positive, got {size.tolist()}")
    return size, origin


def _check_spacing(name, spacing, size):
    try:
        s = float(spacing)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {spacing!r}") from None
    if not math.isfinite(s):
        raise ValueError(f"{name} must be finite, got {spacing!r}")
    if s <= 0.0:
        raise ValueError(f"{name} must be positive, got {s}")
    if s > float(np.min(size)):
        raise ValueError(
            f"{name} = {s} is larger than the ply (size {np.asarray(size).tolist()}); "
            "it must not exceed the shorter side")
    return s


# ----------------------------------------------------------------------------- basic geometry

def triangle_areas(points, cells):
    """Signed areas A = ½ (x1 − x0) × (x2 − x0) of the triangles (positive if CCW)."""
    p = np.asarray(points, dtype=float)[np.asarray(cells, dtype=np.int64)]
    d1 = p[:, 1] - p[:, 0]
    d2 = p[:, 2] - p[:, 0]
    return 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])


def _edge_lengths(points, cells):
    p = np.asarray(points, dtype=float)[np.asarray(cells, dtype=np.int64)]
    return np.stack([np.linalg.norm(p[:, (k + 1) % 3] - p[:, k], axis=1) for k in range(3)],
                    axis=1)


def min_altitude(points, cells):
    """Smallest triangle altitude min_T 2|A_T| / max_e |e| (mm).

    For explicit dynamics the stable step of a triangle is of order altitude / wave speed,
    so this length (not the mean spacing) sets the time step.
    """
    cells = np.asarray(cells, dtype=np.int64)
    if cells.size == 0:
        raise ValueError("mesh has no cells")
    return float(np.min(2.0 * np.abs(triangle_areas(points, cells))
                        / _edge_lengths(points, cells).max(axis=1)))


def mesh_quality(points, cells):
    """Summary of a triangle mesh.

    Returns a dict with
      min_altitude  min_T 2|A_T| / (longest edge of T)
      min_area, max_area, total_area   of the |A_T|
      min_edge, max_edge               edge lengths
      num_cells, num_nodes
      num_inverted  number of triangles with A_T <= 0 (clockwise or degenerate)
    """
    points = np.asarray(points, dtype=float)
    cells = np.asarray(cells, dtype=np.int64)
    if cells.size == 0:
        raise ValueError("mesh has no cells")
    a = triangle_areas(points, cells)
    el = _edge_lengths(points, cells)
    return {
        "min_altitude": float(np.min(2.0 * np.abs(a) / el.max(axis=1))),
        "min_area": float(np.min(np.abs(a))),
        "max_area": float(np.max(np.abs(a))),
        "total_area": float(np.sum(np.abs(a))),
        "min_edge": float(el.min()),
        "max_edge": float(el.max()),
        "num_cells": int(cells.shape[0]),
        "num_nodes": int(points.shape[0]),
        "num_inverted": int(np.count_nonzero(a <= 0.0)),
    }


def fibre_alignment(points, cells, warp_angle_deg):
    """Fraction of triangles with one edge parallel to the warp and another to the weft.

    An edge e is parallel to a unit direction a if |e × a| / |e| < 1e-8 (the sine of the
    angle between them, i.e. 1e-8 rad). A triangle counts as aligned if one of its edges is
    parallel to a1 = (cos θ, sin θ) and a different edge to a2 = (−sin θ, cos θ). A value
    below 1 (apart from a few boundary pieces) means the mesh will lock in shear (§5).
    """
    theta = math.radians(float(_check_finite("warp angle", warp_angle_deg)))
    a1 = np.array([math.cos(theta), math.sin(theta)])
    a2 = np.array([-math.sin(theta), math.cos(theta)])
    points = np.asarray(points, dtype=float)
    cells = np.asarray(cells, dtype=np.int64)
    if cells.size == 0:
        raise ValueError("mesh has no cells")
    p = points[cells]
    e = np.stack([p[:, (k + 1) % 3] - p[:, k] for k in range(3)], axis=1)  # (M, 3, 2)
    length = np.linalg.norm(e, axis=2)
    sin1 = np.abs(e[..., 0] * a1[1] - e[..., 1] * a1[0]) / length
    sin2 = np.abs(e[..., 0] * a2[1] - e[..., 1] * a2[0]) / length
    par1 = sin1 < _ALIGN_TOL
    par2 = sin2 < _ALIGN_TOL
    # one edge along a1 and a *different* edge along a2 (an edge cannot be both)
    aligned = par1.any(axis=1) & par2.any(axis=1)
    return float(np.count_nonzero(aligned)) / cells.shape[0]


# ----------------------------------------------------------------------------- lattice

def lattice_frame(size, theta_deg, s):
    """Lattice vectors e1 = s1 a1, e2 = s2 a2 and the class of the angle.

    class "grid" (θ ≡ 0 mod 90°): the yarns follow the rectangle sides; n = max(1, round(L/s))
        cells per side, the two steps L/n may differ slightly (rectangles, legs on the yarns).
    class "diamond" (θ ≡ 45 mod 90°): nodes (h m, h n), m + n even, with |e1| = |e2| = h √2;
        h = L/q is chosen so that both sides are integer multiples of h if possible (see
        `_diamond_step`); otherwise h fits the shorter side and the two shorter edges are cut
        like a general angle.
    class "general": |e1| = |e2| = s, the lattice is anchored at the origin corner.
    Directions of the 0°/45° classes are built from exact components (±1, 0), (±1, ±1)/√2.
    """
    Lx, Ly = size
    t = math.fmod(theta_deg, 360.0)
    if t < 0:
        t += 360.0
    r90 = math.fmod(t, 90.0)
    tol = 1e-9
    if min(r90, 90.0 - r90) < tol:
        k = int(round(t / 90.0)) % 4
        a1 = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)][k]
        a1 = np.array(a1)
        a2 = np.array([-a1[1], a1[0]])
        nx = max(1, int(round(Lx / s)))
        ny = max(1, int(round(Ly / s)))
        hx, hy = Lx / nx, Ly / ny
        # the lattice step along a direction is the step of the axis it follows
        s1 = hx if a1[0] != 0.0 else hy
        s2 = hx if a2[0] != 0.0 else hy
        return "grid", a1 * s1, a2 * s2, (hx, hy)
    if abs(r90 - 45.0) < tol:
        k = int(round((t - 45.0) / 90.0)) % 4
        sx, sy = [(1, 1), (-1, 1), (-1, -1), (1, -1)][k]
        h, exact = _diamond_step(Lx, Ly, s)
        e1 = np.array([sx * h, sy * h])
        e2 = np.array([-e1[1], e1[0]])
        return ("diamond" if exact else "diamond-cut"), e1, e2, (h, h)
    th = math.radians(theta_deg)
    a1 = np.array([math.cos(th), math.sin(th)])
    a2 = np.array([-math.sin(th), math.cos(th)])
    return "general", a1 * s, a2 * s, (s, s)


def _diamond_step(Lx, Ly, s):
    """Node step h of a 45° lattice (nodes (h m, h n), m + n even; yarn spacing h √2).

    Prefers an h for which Lx/h and Ly/h are both integers (then every rectangle side runs
    along lattice diagonals, boundary triangles are half-diamonds with their legs on the
    yarns, and only corners at an odd (m + n) give quarter pieces, which are dropped,
    `drop_corner_quarters`). Such an h exists iff
    Lx/Ly is rational: h = Ly/q with q a multiple of the reduced denominator of Lx/Ly.
    Among those, the one closest to h0 = s/√2 (in log) within H45_RANGE·h0 is taken.
    Rhombic lattices (different steps in x and y) are NOT used: their edges would miss the
    ±45° yarns by a small angle δ, and with C11 ≈ 1e4 N/mm against G ≈ 0.1 N/mm even
    δ ≈ 0.3° locks (C δ² ~ G). If no common h exists, h = Lshort/round(Lshort/h0) fits the
    shorter side exactly (the long edges stay clean) and the two short edges are clipped.
    Returns (h, exact).
    """
    h0 = s / math.sqrt(2.0)
    ratio = Fraction(Lx / Ly).limit_denominator(10000)
    if abs(float(ratio) - Lx / Ly) <= 1e-12 * (Lx / Ly):
        q = ratio.denominator  # Lx/Ly = p/q reduced: h = Ly/(q k) gives Lx/h = p k
        best = None
        kmin = max(1, int(math.floor(Ly / (q * h0 * H45_RANGE[1]))))
        kmax = max(kmin, int(math.ceil(Ly / (q * h0 * H45_RANGE[0]))))
        for k in range(kmin, kmax + 1):
            h = Ly / (q * k)
            if H45_RANGE[0] <= h / h0 <= H45_RANGE[1]:
                err = abs(math.log(h / h0))
                if best is None or err < best[0]:
                    best = (err, h)
        if best is not None:
            return best[1], True
    Ls = min(Lx, Ly)
    return Ls / max(1, int(round(Ls / h0))), False


def _clip(poly, box):
    """Sutherland–Hodgman clipping of a convex polygon (K, 2) by the box (x0, x1, y0, y1).

    Intersection points get the exact coordinate of the clipping line. Points on a line
    count as inside. Returns a list of (x, y) tuples (possibly empty)."""
    x0, x1, y0, y1 = box
    out = [tuple(p) for p in poly]
    for axis, value, sign in ((0, x0, 1.0), (0, x1, -1.0), (1, y0, 1.0), (1, y1, -1.0)):
        if not out:
            break
        inp, out = out, []
        n = len(inp)
        for k in range(n):
            p, q = inp[k], inp[(k + 1) % n]
            dp = sign * (p[axis] - value)
            dq = sign * (q[axis] - value)
            if dp >= 0.0:
                out.append(p)
            if (dp >= 0.0) != (dq >= 0.0) and dp != 0.0 and dq != 0.0:
                t = dp / (dp - dq)
                other = 1 - axis
                c = p[other] + t * (q[other] - p[other])
                out.append((value, c) if axis == 0 else (c, value))
    return out


def polygon_area(pts):
    pts = np.asarray(pts, dtype=float)
    if len(pts) < 3:
        return 0.0
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def ear_clip(ids, xy, eps_area):
    """Triangulate a (possibly degenerate) CCW polygon given by vertex ids and coordinates.

    An ear is a strictly convex vertex (area > eps_area) whose triangle contains no other
    polygon vertex (closed, so collinear boundary vertices are never hidden in an edge);
    of the ears, the one with the largest altitude 2A/(longest edge) is cut first (greedy,
    it keeps slivers out of the cut boundary pieces). Parts of zero area are dropped."""
    ids = list(ids)
    tris = []
    guard = 0
    while len(ids) >= 3 and guard < 100:
        guard += 1
        n = len(ids)
        if n == 3:
            a, b, c = (xy[i] for i in ids)
            if _tri_area(a, b, c) > eps_area:
                tris.append(tuple(ids))
            break
        best = None
        for k in range(n):
            ia, ib, ic = ids[k - 1], ids[k], ids[(k + 1) % n]
            a, b, c = xy[ia], xy[ib], xy[ic]
            area = _tri_area(a, b, c)
            if area <= eps_area:
                continue
            ok = True
            for j in ids:
                if j in (ia, ib, ic):
                    continue
                p = xy[j]
                if (_tri_area(a, b, p) >= -eps_area and _tri_area(b, c, p) >= -eps_area
                        and _tri_area(c, a, p) >= -eps_area):
                    ok = False
                    break
            if ok:
                longest = max(math.dist(a, b), math.dist(b, c), math.dist(c, a))
                altitude = 2.0 * area / longest
                if best is None or altitude > best[0]:
                    best = (altitude, k, (ia, ib, ic))
        if best is not None:
            tris.append(best[2])
            del ids[best[1]]
        else:
            rest = polygon_area([xy[i] for i in ids])
            if abs(rest) > 1e3 * eps_area:
                raise RuntimeError("aligned_lattice: could not triangulate a boundary polygon")
            break
    return tris


def simple_loops(ids):
    """Split a closed vertex-id cycle at repeated ids into simple loops (consecutive
    duplicates removed): (a, B, b, B, c) -> (B, b), (a, B, c)."""
    ids = [v for m, v in enumerate(ids) if v != ids[m - 1]]
    loops = []
    stack = []
    for v in ids + ids[:1]:
        if v in stack:
            k = stack.index(v)
            loops.append(stack[k:])
            del stack[k + 1:]
        else:
            stack.append(v)
    if len(stack) > 1:
        loops.append(stack[:-1] if stack[-1] == stack[0] else stack)
    return [lp for lp in loops if len(lp) >= 3]


def _tri_area(a, b, c):
    return 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


DIAGONALS = ("one_way", "centre")


def aligned_lattice(size, origin=(0.0, 0.0), warp_angle_deg=0.0, spacing=2.5, diagonals="one_way"):
    """Fibre-aligned triangle lattice of the rectangular ply R = origin + [0, Lx] × [0, Ly].

    Lattice nodes X = X0 + i e1 + j e2 with e1 = s1 a1 (warp), e2 = s2 a2 (weft),
    a1 = (cos θ, sin θ), a2 = (−sin θ, cos θ), X0 = origin. Every lattice cell (a rhombus,
    square for s1 = s2) is split by one of its diagonals into two right triangles whose legs
    are e1 and e2, so every triangle inside R has one edge along the warp and one along the
    weft. The lattice is cut by R:

    * θ ≡ 0 (mod 90°): axis-aligned grid with n = max(1, round(L/s)) cells per side, steps
      Lx/nx and Ly/ny (may differ slightly); no cutting, every triangle aligned.
    * θ ≡ 45 (mod 90°): diamond lattice, nodes (h m, h n) relative to the origin with m + n
      even, h ≈ s/√2 chosen so that Lx/h and Ly/h are integers (see `_diamond_step`). The
      rectangle sides then run along diamond diagonals; the diagonal used to split each cut
      diamond is the one on the side, so boundary triangles are half-diamonds (legs on the
      yarns) and only corners at odd m + n give quarter pieces (legs on the sides, one yarn
      edge, the corner on no yarn line); these are dropped (`drop_corner_quarters`), so that
      every triangle has a warp and a weft edge: the area is Lx·Ly less 0 or h² (two odd
      corners, ≤ 0.72 s² for h ≤ 1.2 s/√2), those corners cut off along a yarn.
    * other angles (and the two short sides of a 45° ply whose sides admit no common h):
      each lattice triangle of a cut cell is clipped by R (Sutherland–Hodgman), then with
      r = MERGE_FRACTION·s (0.4 s): (a) side points closer than r are merged (a corner
      absorbs them, other side points only along their own side); (b) an interior lattice
      node closer than r to a side moves onto the nearest boundary vertex of a cut piece it
      belongs to (each boundary vertex takes at most one node); the pieces are triangulated
      by ear clipping (largest altitude first) and degenerate triangles dropped. Boundary
      triangles, and interior triangles touching a moved node, are then NOT aligned and lock
      locally; the smallest altitude (`min_altitude`, set by these cut pieces; about
      0.12–0.3 s, against ≈ 0.7 s for 0°/45° lattices) sets the time step.

    A cut cell is split by the diagonal that adds no cut vertex if there is one (0°/45°),
    otherwise by the diagonal closer to the normal of the side(s) cutting it (a diagonal
    nearly parallel to a side would leave slivers). The result is counter-clockwise,
    conforming (checked, RuntimeError otherwise), has no duplicate or unused nodes, boundary
    nodes lie exactly on the sides of R, and the areas sum to Lx·Ly to round-off (before a
    45° lattice's corners are dropped). At a general angle the points where a side cuts the
    lattice lie between yarn crossings, each on one yarn line at most, and the cut pieces
    lack a warp or a weft edge: the implicit yarn tension refuses such a ply.

    Diagonals of the uncut cells: ``"one_way"`` splits every cell along c0–c2 (e1 + e2): the
    mesh is only mirror-symmetric about that diagonal direction, and a ply draped over an
    axisymmetric punch picks up a spurious two-fold pattern in its shear map. ``"centre"``
    splits each cell by the diagonal that points away from the ply centre C (the cell centre
    X_c relative to C in lattice coordinates (ξ, η): c0–c2 where ξη > 0, c1–c3 where ξη < 0):
    the mesh then has the symmetry of the lattice about C — 4-fold for a square 0/90 ply whose
    centre is a lattice node (even number of cells per side), and likewise for 45° diamond
    lattices. Cut cells keep their own rule.

    Parameters: size (Lx, Ly) > 0; origin (x0, y0); warp_angle_deg θ; spacing s, the target
    yarn-direction edge length (0 < s <= min(Lx, Ly)); diagonals "one_way" | "centre".
    Returns (points (N, 2) float64, cells (M, 3) int64).
    """
    size, origin = _check_rectangle(size, origin)
    if diagonals not in DIAGONALS:
        raise ValueError(f"lattice diagonals must be one of {DIAGONALS}, got {diagonals!r}")
    theta = float(_check_finite("warp angle", warp_angle_deg))
    s = _check_spacing("lattice spacing", spacing, size)
    Lx, Ly = size
    x0, y0 = origin
    x1, y1 = x0 + Lx, y0 + Ly
    box = (x0, x1, y0, y1)
    kind, e1, e2, _ = lattice_frame(size, theta, s)
    hmin = min(np.linalg.norm(e1), np.linalg.norm(e2))  # shortest lattice edge (yarn step)
    Lmax = max(Lx, Ly, abs(x0), abs(y0), abs(x1), abs(y1))
    tol = 1e-9 * max(hmin, 1e-300) + 8 * np.finfo(float).eps * Lmax
    eps_area = 1e-10 * hmin * hmin

    # lattice coordinates (ξ, η) of the rectangle corners: X − X0 = ξ e1 + η e2
    E = np.column_stack([e1, e2])
    corners = np.array([[0.0, 0.0], [Lx, 0.0], [Lx, Ly], [0.0, Ly]])
    lc = np.linalg.solve(E, corners.T).T
    i_lo, i_hi = int(math.floor(lc[:, 0].min() - 1e-9)), int(math.ceil(lc[:, 0].max() + 1e-9))
    j_lo, j_hi = int(math.floor(lc[:, 1].min() - 1e-9)), int(math.ceil(lc[:, 1].max() + 1e-9))
    nj = j_hi - j_lo + 1  # nodes along e2
    I, J = np.meshgrid(np.arange(i_lo, i_hi + 1), np.arange(j_lo, j_hi + 1), indexing="ij")
    nodes = origin + I.reshape(-1, 1) * e1 + J.reshape(-1, 1) * e2
    # snap nodes that lie on a side (0°/45° lattices) to its exact coordinate
    for axis, values in ((0, (x0, x1)), (1, (y0, y1))):
        for v in values:
            nodes[np.abs(nodes[:, axis] - v) < tol, axis] = v

    def nid(i, j):
        return (i - i_lo) * nj + (j - j_lo)

    # lattice cells (i, j): corners c0 = (i, j), c1 = (i+1, j), c2 = (i+1, j+1), c3 = (i, j+1)
    ci, cj = np.meshgrid(np.arange(i_lo, i_hi), np.arange(j_lo, j_hi), indexing="ij")
    ci, cj = ci.ravel(), cj.ravel()
    quad = np.stack([nid(ci, cj), nid(ci + 1, cj), nid(ci + 1, cj + 1), nid(ci, cj + 1)], axis=1)
    qx, qy = nodes[quad, 0], nodes[quad, 1]
    inside = ((qx >= x0 - tol) & (qx <= x1 + tol) & (qy >= y0 - tol) & (qy <= y1 + tol)).all(1)
    outside = ((qx <= x0 + tol).all(1) | (qx >= x1 - tol).all(1)
               | (qy <= y0 + tol).all(1) | (qy >= y1 - tol).all(1))
    q_in = quad[inside]
    # split along the diagonal c0–c2: (c0, c1, c2) and (c0, c2, c3), or c1–c3: (c0, c1, c3) and
    # (c1, c2, c3), all CCW
    if diagonals == "centre":
        rel = np.linalg.solve(E, (nodes[q_in].mean(axis=1) - (origin + 0.5 * np.asarray(size))).T).T
        along = rel[:, 0] * rel[:, 1] >= 0.0
    else:
        along = np.ones(len(q_in), dtype=bool)
    qa, qb = q_in[along], q_in[~along]
    tris = [np.concatenate([qa[:, [0, 1, 2]], qa[:, [0, 2, 3]], qb[:, [0, 1, 3]], qb[:, [1, 2, 3]]])]

    r_merge = MERGE_FRACTION * hmin
    # cut cells: a split that adds no vertex (0°/45°: the side runs along a diagonal) if there
    # is one, else the diagonal closest to the normals of the cutting sides (a diagonal
    # nearly parallel to a side would leave a sliver between it and the side)
    cut_polys = []  # lists of coordinates
    diag = (e1 + e2) / np.linalg.norm(e1 + e2), (e2 - e1) / np.linalg.norm(e2 - e1)
    for q in quad[~inside & ~outside]:
        c = nodes[q]
        choice = None
        options = []
        for split in (((0, 1, 2), (0, 2, 3)), ((0, 1, 3), (1, 2, 3))):
            polys = [_clip(c[list(t)], box) for t in split]
            polys = [p for p in polys if len(p) >= 3 and polygon_area(p) > eps_area]
            new = any(np.min(np.abs(c - v).max(axis=1)) > tol for p in polys for v in p)
            options.append(polys)
            if not new and choice is None:
                choice = polys
        if choice is None:
            cx, cy = c[:, 0], c[:, 1]
            cut_x = any(cx.min() < v - tol and cx.max() > v + tol for v in (x0, x1))
            cut_y = any(cy.min() < v - tol and cy.max() > v + tol for v in (y0, y1))
            score = [cut_x * abs(d[0]) + cut_y * abs(d[1]) for d in diag]
            choice = options[int(score[1] > score[0] + 1e-12)]
        cut_polys.extend(choice)

    # ---- global vertex list: lattice nodes + cut vertices, merged by tolerance
    extra = [v for p in cut_polys for v in p]
    allpts = np.vstack([nodes, np.asarray(extra, dtype=float).reshape(-1, 2)])
    for axis, values in ((0, (x0, x1)), (1, (y0, y1))):
        for v in values:
            allpts[np.abs(allpts[:, axis] - v) < tol, axis] = v
    poly_ids, k = [], len(nodes)
    for p in cut_polys:
        poly_ids.append(list(range(k, k + len(p))))
        k += len(p)

    from scipy.spatial import cKDTree
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    tree = cKDTree(allpts)
    pairs = tree.query_pairs(r=tol, output_type="ndarray")
    n_all = len(allpts)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs) else
                       (np.zeros(0), (np.zeros(0, int), np.zeros(0, int))), shape=(n_all, n_all))
    _, label = connected_components(graph, directed=False)
    rep = np.full(label.max() + 1, n_all, dtype=np.int64)  # smallest index of each cluster
    np.minimum.at(rep, label, np.arange(n_all))
    remap = rep[label]

    # ---- (a) side points closer than r_merge: corners absorb, side points along their side
    on_x = (allpts[:, 0] == x0) | (allpts[:, 0] == x1)
    on_y = (allpts[:, 1] == y0) | (allpts[:, 1] == y1)
    prio = np.where(on_x & on_y, 0, np.where(on_x | on_y, 1, 2))
    uniq = np.unique(remap)
    cand = uniq[prio[uniq] < 2]
    cand = cand[np.lexsort((cand, prio[cand]))]
    assigned = np.zeros(n_all, dtype=bool)
    target = np.arange(n_all)
    for c in cand:
        if assigned[c]:
            continue
        assigned[c] = True
        for j in tree.query_ball_point(allpts[c], r_merge):
            j = remap[j]
            if assigned[j] or prio[j] == 2 or prio[j] < prio[c]:
                continue
            if prio[j] == 1 and prio[c] == 1:
                same = ((on_x[j] and allpts[j, 0] == allpts[c, 0])
                        or (on_y[j] and allpts[j, 1] == allpts[c, 1]))
                if not same:
                    continue
            assigned[j] = True
            target[j] = c
    remap = target[remap]

    # ---- (b) interior nodes closer than r_merge to a side move onto the nearest boundary
    # vertex of a cut piece they belong to (each boundary vertex takes at most one node)
    dist_side = np.min(np.abs(np.column_stack([allpts[:, 0] - x0, x1 - allpts[:, 0],
                                               allpts[:, 1] - y0, y1 - allpts[:, 1]])), axis=1)
    pairs = set()
    for ids in poly_ids:
        ids = {int(remap[i]) for i in ids}
        inner = [i for i in ids if prio[i] == 2 and dist_side[i] < r_merge]
        bnd = [i for i in ids if prio[i] < 2]
        pairs.update((n, b) for n in inner for b in bnd)
    pairs = sorted(pairs, key=lambda nb: (math.dist(allpts[nb[0]], allpts[nb[1]]), nb))
    moved_to = {}
    taken = set()
    for n, b in pairs:
        if n in moved_to or b in taken or math.dist(allpts[n], allpts[b]) > 2.0 * r_merge:
            continue
        moved_to[n] = b
        taken.add(b)
    target = np.arange(n_all)
    for n, b in moved_to.items():
        target[n] = b
    remap = target[remap]

    # ---- triangles: uncut lattice triangles, then the cut pieces (pinched pieces split)
    tri0 = np.asarray(tris[0], dtype=np.int64)
    tri_in = remap[tri0]
    moved = (tri_in != tri0).any(axis=1)
    out = [tri_in[~moved]]
    extra_tris = [tuple(t) for t in tri_in[moved]]
    for ids in poly_ids:
        ids = [int(remap[i]) for i in ids]
        for loop in simple_loops(ids):
            if len(loop) >= 3:
                extra_tris.extend(ear_clip(loop, allpts, eps_area))
    if extra_tris:
        extra_tris = np.asarray(extra_tris, dtype=np.int64).reshape(-1, 3)
        a = triangle_areas(allpts, extra_tris)
        out.append(extra_tris[a > eps_area])
    cells = np.concatenate(out).astype(np.int64)

    # ---- compact numbering (lattice order first, then cut points)
    used = np.unique(cells)
    new_index = np.full(n_all, -1, dtype=np.int64)
    new_index[used] = np.arange(len(used))
    points = np.ascontiguousarray(allpts[used], dtype=np.float64)
    cells = new_index[cells]
    _validate(points, cells, box, eps_area)
    if kind == "diamond":
        points, cells = drop_corner_quarters(points, cells, theta)
    return points, cells


def drop_corner_quarters(points, cells, warp_angle_deg):
    """A 45° lattice without the quarter pieces at its corners at an odd m + n.

    On a diamond lattice (θ ≡ 45° mod 90°, sides along diamond diagonals, `_diamond_step`)
    every triangle is a half-diamond with a warp and a weft edge, except at a corner of R at
    an odd m + n: there the quarter piece (h²/2) has the two sides and one yarn edge, and its
    corner vertex is on no yarn line. Only the shear resists its stretch across that yarn
    (the implicit yarn tension has no segment there, docs/implicit-tension.md), so it is
    dropped with its corner: the outline loses a right isosceles corner of legs h, cut along
    the yarn, and the area is

        A = Lx Ly − (h²/2) · (number of odd corners: 0 or 2; of 0, p, p + q, q for
                               Lx = p h, Ly = q h).

    A corner at an even m + n is a node on one yarn line (the other runs out of the ply at
    once): its two half-diamonds each have a warp and a weft edge and are kept (a clamp there
    grips that yarn's end). Returns (points, cells), the nodes left unused removed (the
    others in their order). Unchanged if every triangle has both edges, or if nothing would
    be left.
    """
    warp, weft = yarn_lines(points, cells, warp_angle_deg)
    bad = unheld_cells(cells, len(points), warp, weft)
    if not bad.size or bad.size == len(cells):
        return points, cells
    cells = np.delete(cells, bad, axis=0)
    used = np.unique(cells)
    new_index = np.full(len(points), -1, dtype=np.int64)
    new_index[used] = np.arange(len(used))
    return np.ascontiguousarray(points[used]), new_index[cells]


def _validate(points, cells, box, eps_area):
    """Internal consistency: CCW, area Lx·Ly, conforming, boundary on the sides."""
    x0, x1, y0, y1 = box
    a = triangle_areas(points, cells)
    if np.any(a <= eps_area):
        raise RuntimeError(f"ply mesh: {np.count_nonzero(a <= eps_area)} inverted or "
                           "degenerate triangles")
    area = (x1 - x0) * (y1 - y0)
    if abs(a.sum() - area) > 1e-9 * area:
        raise RuntimeError(f"ply mesh: area {a.sum()} differs from {area}")
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]),
                    axis=1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    if np.any(count > 2):
        raise RuntimeError("ply mesh: an edge is shared by more than two triangles")
    b = uniq[count == 1]
    p, q = points[b[:, 0]], points[b[:, 1]]
    on = (((p[:, 0] == x0) & (q[:, 0] == x0)) | ((p[:, 0] == x1) & (q[:, 0] == x1))
          | ((p[:, 1] == y0) & (q[:, 1] == y0)) | ((p[:, 1] == y1) & (q[:, 1] == y1)))
    if not np.all(on):
        raise RuntimeError(f"ply mesh: {np.count_nonzero(~on)} boundary edges are not on "
                           "the sides of the ply (non-conforming mesh)")


# ----------------------------------------------------------------------------- gmsh

def _gmsh_is_initialized(gmsh):
    """gmsh.isInitialized() where it exists (gmsh >= 4.9); for gmsh 4.8 (Debian 12) probe
    General.Version, which is empty before initialisation and raises after finalisation
    (the probe's "not initialized" message on the C stdout/stderr is silenced)."""
    if hasattr(gmsh, "isInitialized"):
        return bool(gmsh.isInitialized())
    import os
    import sys
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        try:
            version = gmsh.option.getString("General.Version")
        except Exception:
            version = ""
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [null]:
            os.close(fd)
    return bool(version)


@contextmanager
def gmsh_session(options=(), terminal=False):
    """A usable gmsh module for a block of code, whoever initialised it.

    gmsh is initialised here (and finalised on exit) unless the caller already did; then the
    caller's current model and the values of ``options`` (and General.Terminal) are restored
    on exit. Terminal output is off unless ``terminal``.
    """
    import gmsh

    owner = not _gmsh_is_initialized(gmsh)
    if owner:
        gmsh.initialize(readConfigFiles=False)
    saved, prev_model = {}, None
    if not owner:
        try:
            prev_model = gmsh.model.getCurrent()
        except Exception:  # no current model
            prev_model = None
        for n in ("General.Terminal", *options):
            try:
                saved[n] = gmsh.option.getNumber(n)
            except Exception:
                pass
    try:
        gmsh.option.setNumber("General.Terminal", 1 if terminal else 0)
        yield gmsh
    finally:
        if owner:
            gmsh.finalize()
        else:
            for n, v in saved.items():
                gmsh.option.setNumber(n, v)
            if prev_model:
                try:
                    gmsh.model.setCurrent(prev_model)
                except Exception:
                    pass


def unstructured_mesh(size, origin=(0.0, 0.0), h=2.5):
    """Unstructured triangle mesh of the ply rectangle by gmsh (for comparison, §5).

    gmsh built-in kernel rectangle origin + [0, Lx] × [0, Ly], 2-D Frontal-Delaunay
    (Mesh.Algorithm = 6) with target size h (0 < h <= min(Lx, Ly)). Only the triangles are
    returned, nodes renumbered compactly, oriented CCW, boundary nodes snapped exactly onto
    the sides. No MPI: call it on one rank and distribute. If gmsh is already initialised
    by the caller it is not finalised, and the caller's current model and the changed
    options (General.Terminal, mesh sizes, algorithm) are restored.
    Returns (points (N, 2) float64, cells (M, 3) int64).
    """
    size, origin = _check_rectangle(size, origin)
    h = _check_spacing("mesh size h", h, size)
    Lx, Ly = size
    x0, y0 = origin
    x1, y1 = x0 + Lx, y0 + Ly
    options = ("Mesh.Algorithm", "Mesh.CharacteristicLengthMin", "Mesh.CharacteristicLengthMax",
               "Mesh.CharacteristicLengthFromPoints", "Mesh.CharacteristicLengthExtendFromBoundary")
    with gmsh_session(options) as gmsh:
        gmsh.model.add("fenicsx_drape_ply")
        try:
            geo = gmsh.model.geo
            p = [geo.addPoint(x, y, 0.0, h) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
            lines = [geo.addLine(p[k], p[(k + 1) % 4]) for k in range(4)]
            loop = geo.addCurveLoop(lines)
            geo.addPlaneSurface([loop])
            geo.synchronize()
            gmsh.option.setNumber("Mesh.Algorithm", 6)
            gmsh.option.setNumber("Mesh.CharacteristicLengthMin", 0.0)
            gmsh.option.setNumber("Mesh.CharacteristicLengthMax", h)
            gmsh.option.setNumber("Mesh.CharacteristicLengthFromPoints", 1)
            gmsh.option.setNumber("Mesh.CharacteristicLengthExtendFromBoundary", 1)
            gmsh.model.mesh.generate(2)
            tags, coords, _ = gmsh.model.mesh.getNodes()
            _, node_tags = gmsh.model.mesh.getElementsByType(2)
        finally:
            gmsh.model.remove()

    tags = np.asarray(tags, dtype=np.int64)
    xyz = np.asarray(coords, dtype=float).reshape(-1, 3)
    tri = np.asarray(node_tags, dtype=np.int64).reshape(-1, 3)
    lookup = np.full(tags.max() + 1, -1, dtype=np.int64)
    lookup[tags] = np.arange(len(tags))
    tri = lookup[tri]
    used = np.unique(tri)
    new_index = np.full(len(tags), -1, dtype=np.int64)
    new_index[used] = np.arange(len(used))
    points = np.ascontiguousarray(xyz[used, :2], dtype=np.float64)
    cells = new_index[tri]
    tol = 1e-9 * h
    for axis, values in ((0, (x0, x1)), (1, (y0, y1))):
        for v in values:
            points[np.abs(points[:, axis] - v) < tol, axis] = v
    a = triangle_areas(points, cells)
    cells[a < 0] = cells[a < 0][:, [0, 2, 1]]
    return points, cells.astype(np.int64)


def read_mesh_file(path):
    """Triangles of a flat ply mesh from a file (gmsh .msh, .vtk, .xdmf, … read by meshio).

    The mesh must lie in a plane z = const (its x, y are the reference coordinates). A mesh
    whose triangles are all clockwise (normal −z) is reordered; a mesh with both orientations
    or with degenerate triangles is refused. Returns (points (N, 2), cells (M, 3) int64).
    """
    from pathlib import Path

    import meshio

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"mesh file not found: {path}")
    try:
        m = meshio.read(path)
    except Exception as exc:  # meshio raises many types for unreadable files
        raise ValueError(f"mesh file {path} could not be read: {exc}") from None
    tri = [c.data for c in m.cells if c.type == "triangle"]
    if not tri:
        raise ValueError(f"mesh file {path} has no triangles")
    cells = np.concatenate(tri).astype(np.int64)
    xyz = np.asarray(m.points, dtype=float)
    if xyz.shape[1] == 3:
        extent = float(np.ptp(xyz[:, :2], axis=0).max())
        if np.ptp(xyz[:, 2]) > 1e-9 * max(extent, 1.0):
            raise ValueError(f"mesh file {path} is not flat (z varies by {np.ptp(xyz[:, 2]):.3g} mm): "
                             "a ply mesh is the flat reference of the ply")
    used = np.unique(cells)
    renumber = np.full(xyz.shape[0], -1, dtype=np.int64)
    renumber[used] = np.arange(used.size)
    points = np.ascontiguousarray(xyz[used, :2])
    cells = renumber[cells]
    area = triangle_areas(points, cells)
    if np.all(area < 0):
        cells = cells[:, [0, 2, 1]]
    elif np.any(area <= 0):
        raise ValueError(f"mesh file {path}: {int(np.sum(area < 0))} inverted and "
                         f"{int(np.sum(area == 0))} degenerate triangle(s) among {len(cells)}")
    return points, np.ascontiguousarray(cells)
