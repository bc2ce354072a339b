"""Ply outlines: a polygon of reference coordinates or a DXF file, and the fibre-aligned
lattice clipped to it.

An outline is a simple closed polygon P = (p_0, …, p_{n−1}) of reference coordinates (mm),
stored counter-clockwise without a repeated closing vertex. :func:`outline_lattice` clips the
warp/weft lattice of `plies.aligned_lattice` to P (docs/method.md §5): every lattice cell
inside P keeps its two aligned triangles, every cell the outline crosses is clipped by P and
its pieces re-triangulated, and the short cut pieces are merged into their neighbours as for
rectangles (MERGE_FRACTION). An axis-parallel rectangle gives exactly the lattice of
`aligned_lattice` (the same function is called).

DXF reading (:func:`read_dxf_outline`) follows the group-code structure of the format
(pairs of lines: an integer group code, then its value): closed LWPOLYLINE and POLYLINE
(flag 70 bit 1; bulges 42 are arcs), CIRCLE, and chains of LINE and ARC entities whose ends
meet. Arcs are replaced by chords of at most ARC_STEP_DEG degrees. The header's $INSUNITS
(0 unitless, 1 inch, 2 foot, 4 mm, 5 cm, 6 m) is compared with the unit the scene declares.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from fenicsx_drape.model.plies import (DIAGONALS, MERGE_FRACTION, aligned_lattice, ear_clip,
                                       lattice_frame, polygon_area, simple_loops,
                                       triangle_areas)

__all__ = ["OutlineError", "check_outline", "outline_lattice", "read_dxf_outline",
           "points_in_polygon", "distance_to_outline", "UNITS", "ARC_STEP_DEG"]

#: length of one unit in mm
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "ft": 304.8}
#: DXF header $INSUNITS codes this reader knows (0: unitless)
DXF_INSUNITS = {0: None, 1: "in", 2: "ft", 4: "mm", 5: "cm", 6: "m"}
#: arcs (ARC, CIRCLE, polyline bulges) become chords of at most this angle (sagitta ≤ 1e-3 R)
ARC_STEP_DEG = 5.0
#: relative distance (to the outline's extent) under which two chain ends meet
CHAIN_TOL = 1e-9


class OutlineError(ValueError):
    """An outline that cannot be a ply: open, self-intersecting, too small, unreadable."""


# ----------------------------------------------------------------------------- polygons

def _segments_intersect(p, q, a, b):
    """Closed segments p–q (k, 2) and a–b (k, 2) intersect (touching counts), elementwise."""
    def orient(u, v, w):
        return np.sign((v[:, 0] - u[:, 0]) * (w[:, 1] - u[:, 1])
                       - (v[:, 1] - u[:, 1]) * (w[:, 0] - u[:, 0]))

    def on_segment(u, v, w):  # w collinear with u–v lies within its bounding box
        return ((np.minimum(u[:, 0], v[:, 0]) <= w[:, 0]) & (w[:, 0] <= np.maximum(u[:, 0], v[:, 0]))
                & (np.minimum(u[:, 1], v[:, 1]) <= w[:, 1]) & (w[:, 1] <= np.maximum(u[:, 1], v[:, 1])))

    o1, o2, o3, o4 = orient(p, q, a), orient(p, q, b), orient(a, b, p), orient(a, b, q)
    proper = (o1 != o2) & (o3 != o4) & (o1 != 0) & (o2 != 0) & (o3 != 0) & (o4 != 0)
    touch = (((o1 == 0) & on_segment(p, q, a)) | ((o2 == 0) & on_segment(p, q, b))
             | ((o3 == 0) & on_segment(a, b, p)) | ((o4 == 0) & on_segment(a, b, q)))
    return proper | touch


def check_outline(vertices, spacing=None, where="outline") -> np.ndarray:
    """The outline as a counter-clockwise (n, 2) float array, or :class:`OutlineError`.

    Accepts n >= 3 finite points, closed or not (a last point equal to the first is dropped,
    as are repeated consecutive points and vertices on a straight line through their
    neighbours, |(p_k − p_{k−1}) × (p_{k+1} − p_k)| ≤ 1e-12 |…||…|). Refuses a polygon whose
    edges cross or touch other than at their shared vertex (self-intersecting), one of zero
    area, and — given the lattice ``spacing`` s — one whose bounding box is narrower than s
    or whose area is below s² (it cannot hold a lattice cell; an outline given in metres or
    inches instead of mm is usually caught here)."""
    try:
        P = np.asarray(vertices, dtype=float)
    except (TypeError, ValueError):
        raise OutlineError(f"{where}: expected [[x, y], ...] (mm), got {vertices!r}") from None
    if P.ndim != 2 or P.shape[1] != 2:
        raise OutlineError(f"{where}: expected [[x, y], ...] (mm), got an array of shape "
                           f"{P.shape}")
    if not np.all(np.isfinite(P)):
        raise OutlineError(f"{where}: coordinates must be finite")
    keep = np.any(P != np.roll(P, 1, axis=0), axis=1)
    P = P[keep] if keep.any() else P[:1]
    changed = True
    while changed and len(P) >= 3:
        d_in = P - np.roll(P, 1, axis=0)
        d_out = np.roll(P, -1, axis=0) - P
        cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
        straight = (np.abs(cross) <= 1e-12 * np.linalg.norm(d_in, axis=1)
                    * np.linalg.norm(d_out, axis=1)) & (np.sum(d_in * d_out, axis=1) > 0)
        changed = bool(straight.any())
        if changed:
            P = np.delete(P, int(np.flatnonzero(straight)[0]), axis=0)
    if len(P) < 3:
        raise OutlineError(f"{where}: needs at least 3 distinct vertices, got {len(P)}")
    n = len(P)
    if n > 3:
        i, j = np.triu_indices(n, 2)
        adjacent = (j - i == n - 1)  # edge 0 and edge n−1 share vertex 0
        i, j = i[~adjacent], j[~adjacent]
        hit = _segments_intersect(P[i], P[(i + 1) % n], P[j], P[(j + 1) % n])
        if hit.any():
            k = int(np.flatnonzero(hit)[0])
            a, b = int(i[k]), int(j[k])
            raise OutlineError(f"{where} is self-intersecting: edge {a} "
                               f"{P[a].tolist()}–{P[(a + 1) % n].tolist()} meets edge {b} "
                               f"{P[b].tolist()}–{P[(b + 1) % n].tolist()}")
    # edges that fold back onto the previous one (a spike of zero width)
    d_in = P - np.roll(P, 1, axis=0)
    d_out = np.roll(P, -1, axis=0) - P
    cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    if np.any((cross == 0.0) & (np.sum(d_in * d_out, axis=1) < 0)):
        raise OutlineError(f"{where} is self-intersecting: an edge folds back onto the previous one")
    area = polygon_area(P)
    if area == 0.0:
        raise OutlineError(f"{where} has zero area")
    if area < 0.0:
        P = P[::-1].copy()
        area = -area
    if spacing is not None:
        s = float(spacing)
        extent = np.ptp(P, axis=0)
        if extent.min() < s or area < s * s:
            raise OutlineError(
                f"{where} is too small for the mesh size {s:g} mm (extent "
                f"{extent[0]:.4g} × {extent[1]:.4g} mm, area {area:.4g} mm²): outline "
                f"coordinates are millimetres (give a DXF's unit with units = \"m\", \"in\", ...)")
    return np.ascontiguousarray(P)


def points_in_polygon(points, polygon) -> np.ndarray:
    """Crossing-number test: True where a point lies inside the polygon (boundary: either)."""
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    P = np.asarray(polygon, dtype=float)
    inside = np.zeros(len(x), dtype=bool)
    for a, b in zip(P, np.roll(P, -1, axis=0)):
        if a[1] == b[1]:
            continue
        crosses = (a[1] > x[:, 1]) != (b[1] > x[:, 1])
        xc = a[0] + (x[:, 1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        inside ^= crosses & (x[:, 0] < xc)
    return inside


def _edge_distances(points, polygon):
    """(m, n) distances of m points to the n edges p_k–p_{k+1} of the polygon."""
    x = np.asarray(points, dtype=float).reshape(-1, 1, 2)
    a = np.asarray(polygon, dtype=float)[None]
    d = np.roll(a, -1, axis=1) - a
    t = np.clip(np.sum((x - a) * d, axis=2) / np.sum(d * d, axis=2), 0.0, 1.0)
    return np.linalg.norm(x - (a + t[..., None] * d), axis=2)


def distance_to_outline(points, polygon) -> np.ndarray:
    """Distance of each point to the polygon's boundary (mm)."""
    return _edge_distances(points, polygon).min(axis=1)


def _drop_close_vertices(P, r):
    """Drop outline vertices closer than r to the previous kept one (the lattice cannot
    resolve them), keeping the one whose turning angle is larger; at least 3 stay."""
    P = list(map(tuple, P))
    changed = True
    while changed and len(P) > 3:
        changed = False
        n = len(P)
        for k in range(n):
            a, b = P[k], P[(k + 1) % n]
            if math.dist(a, b) < r:
                def turn(m):
                    u = np.subtract(P[m], P[m - 1])
                    v = np.subtract(P[(m + 1) % n], P[m])
                    return abs(math.atan2(u[0] * v[1] - u[1] * v[0], float(np.dot(u, v))))
                del P[(k + 1) % n if turn((k + 1) % n) < turn(k) else k]
                changed = True
                break
    return np.asarray(P, dtype=float)


def _as_rectangle(P):
    """(size, origin) if P is an axis-parallel rectangle, else None."""
    if len(P) != 4:
        return None
    lo, hi = P.min(axis=0), P.max(axis=0)
    on_corner = [((p[0] == lo[0]) or (p[0] == hi[0])) and ((p[1] == lo[1]) or (p[1] == hi[1]))
                 for p in P]
    if not all(on_corner) or len({tuple(p) for p in P}) != 4:
        return None
    return (float(hi[0] - lo[0]), float(hi[1] - lo[1])), (float(lo[0]), float(lo[1]))


# ----------------------------------------------------------------------------- clipping

def _clip_by_triangle(subject, tri):
    """Sutherland–Hodgman: the polygon ``subject`` (any simple polygon) clipped by the CCW
    triangle ``tri`` (convex), as a list of (x, y) tuples (possibly empty)."""
    out = [tuple(p) for p in subject]
    for k in range(3):
        if not out:
            break
        a, b = tri[k], tri[(k + 1) % 3]
        nx, ny = -(b[1] - a[1]), b[0] - a[0]  # inward normal of a CCW triangle's edge a→b

        def side(p):
            return nx * (p[0] - a[0]) + ny * (p[1] - a[1])

        inp, out = out, []
        m = len(inp)
        for i in range(m):
            p, q = inp[i], inp[(i + 1) % m]
            dp, dq = side(p), side(q)
            if dp >= 0.0:
                out.append(p)
            if (dp >= 0.0) != (dq >= 0.0) and dp != 0.0 and dq != 0.0:
                t = dp / (dp - dq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    return out


def _crossed_cells(lc):
    """Lattice cells (i, j) whose interior an outline edge passes through, and the edges.

    ``lc`` are the vertices in lattice coordinates (ξ, η); an edge is cut at every integer ξ
    and η, and the midpoint of each piece names the cell it crosses."""
    cells = {}
    n = len(lc)
    for k in range(n):
        a, b = lc[k], lc[(k + 1) % n]
        ts = [0.0, 1.0]
        for axis in (0, 1):
            lo, hi = sorted((a[axis], b[axis]))
            if hi > lo:
                for m in range(int(math.floor(lo)) + 1, int(math.ceil(hi))):
                    ts.append((m - a[axis]) / (b[axis] - a[axis]))
        ts = np.unique(np.clip(ts, 0.0, 1.0))
        mids = 0.5 * (ts[1:] + ts[:-1])
        for t in mids:
            c = a + t * (b - a)
            cells.setdefault((int(math.floor(c[0])), int(math.floor(c[1]))), set()).add(k)
    return cells


def outline_lattice(outline, warp_angle_deg=0.0, spacing=2.5, diagonals="one_way"):
    """Fibre-aligned triangle lattice of the ply bounded by the polygon ``outline``.

    The lattice is that of `plies.aligned_lattice` for the outline's bounding box
    B = [x_lo, x_hi] × [y_lo, y_hi] (nodes X_lo + i e1 + j e2, the steps fitted to B's sides
    at 0°/45°; "centre" diagonals point away from B's centre). Then, with r = MERGE_FRACTION·s:

    * outline vertices closer than r to their neighbour are dropped (the lattice cannot
      resolve them; the larger turning angle is kept);
    * a cell whose interior no outline edge crosses is kept whole if its centre lies inside
      the outline, dropped otherwise — inside, every triangle has one edge along the warp,
      one along the weft and the third on the cell diagonal;
    * a crossed cell is split by its diagonal (the one that adds no vertex if there is one,
      else the one closer to the normals of the crossing edges), each half is clipped by the
      outline (Sutherland–Hodgman, the outline being the subject and the convex half the
      clip region) and the pieces are merged and triangulated as for rectangles: (a) outline
      points closer than r merge — an outline vertex absorbs points of its two edges, other
      points only along their own edge, so the boundary stays on the outline; (b) an
      interior node closer than r to the outline moves onto the nearest boundary vertex of a
      cut piece it belongs to; pieces are ear-clipped (largest altitude first).

    The cut boundary is therefore the outline itself with vertices about s apart (the
    outline's own vertices plus its crossings with the lattice, none closer than r).
    Features narrower than a cell are not resolved. The result is counter-clockwise,
    conforming, its boundary edges lie on the outline and the areas sum to the outline's
    area (after the dropped vertices) to round-off (checked, RuntimeError otherwise).
    An axis-parallel rectangle is passed to `aligned_lattice` (the same lattice bit for bit).

    Returns (points (N, 2) float64, cells (M, 3) int64).
    """
    if diagonals not in DIAGONALS:
        raise ValueError(f"lattice diagonals must be one of {DIAGONALS}, got {diagonals!r}")
    s = float(spacing)
    P = check_outline(outline, s)
    rect = _as_rectangle(P)
    if rect is not None:
        return aligned_lattice(rect[0], rect[1], warp_angle_deg, s, diagonals)
    theta = float(warp_angle_deg)
    lo, hi = P.min(axis=0), P.max(axis=0)
    size = hi - lo
    _, e1, e2, _ = lattice_frame(size, theta, s)
    hmin = min(np.linalg.norm(e1), np.linalg.norm(e2))
    r_merge = MERGE_FRACTION * hmin
    P = check_outline(_drop_close_vertices(P, r_merge), s)
    n_out = len(P)
    Lmax = float(max(np.abs(lo).max(), np.abs(hi).max(), size.max()))
    tol = 1e-9 * hmin + 8 * np.finfo(float).eps * Lmax
    eps_area = 1e-10 * hmin * hmin

    E = np.column_stack([e1, e2])
    lc = np.linalg.solve(E, (P - lo).T).T
    i_lo, i_hi = int(math.floor(lc[:, 0].min() - 1e-9)), int(math.ceil(lc[:, 0].max() + 1e-9))
    j_lo, j_hi = int(math.floor(lc[:, 1].min() - 1e-9)), int(math.ceil(lc[:, 1].max() + 1e-9))
    nj = j_hi - j_lo + 1
    I, J = np.meshgrid(np.arange(i_lo, i_hi + 1), np.arange(j_lo, j_hi + 1), indexing="ij")
    nodes = lo + I.reshape(-1, 1) * e1 + J.reshape(-1, 1) * e2

    def nid(i, j):
        return (i - i_lo) * nj + (j - j_lo)

    ci, cj = np.meshgrid(np.arange(i_lo, i_hi), np.arange(j_lo, j_hi), indexing="ij")
    ci, cj = ci.ravel(), cj.ravel()
    quad = np.stack([nid(ci, cj), nid(ci + 1, cj), nid(ci + 1, cj + 1), nid(ci, cj + 1)], axis=1)
    crossed = _crossed_cells(lc)
    is_cut = np.array([(int(a), int(b)) in crossed for a, b in zip(ci, cj)], dtype=bool)
    centre_in = points_in_polygon(nodes[quad].mean(axis=1), P)
    q_in = quad[~is_cut & centre_in]
    if diagonals == "centre":
        rel = np.linalg.solve(E, (nodes[q_in].mean(axis=1) - 0.5 * (lo + hi)).T).T
        along = rel[:, 0] * rel[:, 1] >= 0.0
    else:
        along = np.ones(len(q_in), dtype=bool)
    qa, qb = q_in[along], q_in[~along]
    tri_whole = np.concatenate([qa[:, [0, 1, 2]], qa[:, [0, 2, 3]], qb[:, [0, 1, 3]],
                                qb[:, [1, 2, 3]]])

    # ---- crossed cells: clip both halves of a diagonal split by the outline
    tangent = np.roll(P, -1, axis=0) - P
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    diag = (e1 + e2) / np.linalg.norm(e1 + e2), (e2 - e1) / np.linalg.norm(e2 - e1)
    cut_polys = []
    for q, a, b in zip(quad[is_cut], ci[is_cut], cj[is_cut]):
        c = nodes[q]
        options, choice = [], None
        for split in (((0, 1, 2), (0, 2, 3)), ((0, 1, 3), (1, 2, 3))):
            polys = [_clip_by_triangle(P, c[list(t)]) for t in split]
            polys = [p for p in polys if len(p) >= 3 and polygon_area(p) > eps_area]
            new = any(np.min(np.abs(c - v).max(axis=1)) > tol for p in polys for v in p)
            options.append(polys)
            if not new and choice is None:
                choice = polys
        if choice is None:
            edges = crossed[(int(a), int(b))]
            score = [sum(abs(d[0] * tangent[k, 1] - d[1] * tangent[k, 0]) for k in edges)
                     for d in diag]
            choice = options[int(score[1] > score[0] + 1e-12)]
        cut_polys.extend(choice)

    # ---- global vertex list: lattice nodes + cut vertices, merged by tolerance
    extra = [v for p in cut_polys for v in p]
    allpts = np.vstack([nodes, np.asarray(extra, dtype=float).reshape(-1, 2)])
    poly_ids, k = [], len(nodes)
    for p in cut_polys:
        poly_ids.append(list(range(k, k + len(p))))
        k += len(p)
    n_all = len(allpts)
    tree = cKDTree(allpts)
    pairs = tree.query_pairs(r=tol, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs) else
                       (np.zeros(0), (np.zeros(0, int), np.zeros(0, int))), shape=(n_all, n_all))
    _, label = connected_components(graph, directed=False)
    rep = np.full(label.max() + 1, n_all, dtype=np.int64)
    np.minimum.at(rep, label, np.arange(n_all))
    remap = rep[label]

    # ---- where each point of a cut piece lies: an outline vertex (prio 0), on outline edge
    # `edge` (prio 1) or inside (prio 2); vertices snap to the outline's coordinates
    near = np.unique(np.concatenate([quad[is_cut].ravel(), np.arange(len(nodes), n_all)]))
    prio = np.full(n_all, 2, dtype=np.int64)
    edge = np.full(n_all, -1, dtype=np.int64)
    dist_side = np.full(n_all, np.inf)
    dv = np.linalg.norm(allpts[near, None, :] - P[None], axis=2)
    de = _edge_distances(allpts[near], P)
    dist_side[near] = de.min(axis=1)
    at_vertex = dv.min(axis=1) < tol
    vk = dv.argmin(axis=1)
    on_edge = ~at_vertex & (de.min(axis=1) < tol)
    prio[near[at_vertex]] = 0
    edge[near[at_vertex]] = vk[at_vertex]  # vertex k joins edges k − 1 and k
    allpts[near[at_vertex]] = P[vk[at_vertex]]
    prio[near[on_edge]] = 1
    edge[near[on_edge]] = de.argmin(axis=1)[on_edge]

    # ---- (a) outline points closer than r_merge: vertices absorb the points of their two
    # edges, other outline points merge along their own edge
    uniq = np.unique(remap)
    cand = uniq[prio[uniq] < 2]
    cand = cand[np.lexsort((cand, prio[cand]))]
    assigned = np.zeros(n_all, dtype=bool)
    target = np.arange(n_all)
    for c in cand:
        if assigned[c]:
            continue
        assigned[c] = True
        if prio[c] == 0:
            edges_c = {int(edge[c]), int(edge[c] - 1) % n_out}
        else:
            edges_c = {int(edge[c])}
        for j in tree.query_ball_point(allpts[c], r_merge):
            j = remap[j]
            if assigned[j] or prio[j] != 1 or int(edge[j]) not in edges_c:
                continue
            assigned[j] = True
            target[j] = c
    remap = target[remap]

    # ---- (b) interior nodes closer than r_merge to the outline move onto the nearest
    # boundary vertex of a cut piece they belong to (each boundary vertex takes one node)
    pairs = set()
    for ids in poly_ids:
        ids = {int(remap[i]) for i in ids}
        inner = [i for i in ids if prio[i] == 2 and dist_side[i] < r_merge]
        bnd = [i for i in ids if prio[i] < 2]
        pairs.update((m, b) for m in inner for b in bnd)
    pairs = sorted(pairs, key=lambda nb: (math.dist(allpts[nb[0]], allpts[nb[1]]), nb))
    moved_to, taken = {}, set()
    for m, b in pairs:
        if m in moved_to or b in taken or math.dist(allpts[m], allpts[b]) > 2.0 * r_merge:
            continue
        moved_to[m] = b
        taken.add(b)
    target = np.arange(n_all)
    for m, b in moved_to.items():
        target[m] = b
    remap = target[remap]

    # ---- triangles: whole cells, then the cut pieces (pinched pieces split)
    tri0 = np.asarray(tri_whole, dtype=np.int64).reshape(-1, 3)
    tri_in = remap[tri0]
    moved = (tri_in != tri0).any(axis=1)
    out = [tri_in[~moved]]
    extra_tris = [tuple(t) for t in tri_in[moved]]
    for ids in poly_ids:
        ids = [int(remap[i]) for i in ids]
        for loop in simple_loops(ids):
            extra_tris.extend(ear_clip(loop, allpts, eps_area))
    if extra_tris:
        extra_tris = np.asarray(extra_tris, dtype=np.int64).reshape(-1, 3)
        out.append(extra_tris[triangle_areas(allpts, extra_tris) > eps_area])
    cells = np.concatenate(out).astype(np.int64)

    used = np.unique(cells)
    new_index = np.full(n_all, -1, dtype=np.int64)
    new_index[used] = np.arange(len(used))
    points = np.ascontiguousarray(allpts[used], dtype=np.float64)
    cells = new_index[cells]
    _validate(points, cells, P, eps_area, 10.0 * tol)
    return points, cells


def _validate(points, cells, P, eps_area, tol):
    """CCW, the outline's area, conforming, boundary edges on the outline."""
    a = triangle_areas(points, cells)
    if np.any(a <= eps_area):
        raise RuntimeError(f"ply mesh: {np.count_nonzero(a <= eps_area)} inverted or "
                           "degenerate triangles")
    area = polygon_area(P)
    if abs(a.sum() - area) > 1e-9 * area:
        raise RuntimeError(f"ply mesh: area {a.sum()} differs from the outline's {area}")
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]),
                    axis=1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    if np.any(count > 2):
        raise RuntimeError("ply mesh: an edge is shared by more than two triangles")
    b = uniq[count == 1]
    mid = 0.5 * (points[b[:, 0]] + points[b[:, 1]])
    off = distance_to_outline(mid, P) > tol
    if np.any(off):
        raise RuntimeError(f"ply mesh: {np.count_nonzero(off)} boundary edges are not on the "
                           "outline (non-conforming mesh)")


# ----------------------------------------------------------------------------- DXF

def _dxf_pairs(path):
    """(group code, value) pairs of an ASCII DXF file."""
    try:
        lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise OutlineError(f"DXF file {path}: {exc}") from None
    if len(lines) % 2:
        lines = lines[:-1] if not lines[-1].strip() else lines
    pairs = []
    for k in range(0, len(lines) - 1, 2):
        try:
            code = int(lines[k].strip())
        except ValueError:
            raise OutlineError(f"DXF file {path}: line {k + 1}: expected a group code, got "
                               f"{lines[k]!r} (binary DXF is not read; save as ASCII DXF)") from None
        pairs.append((code, lines[k + 1].strip()))
    return pairs


def _entities(pairs):
    """Header variables and the entities of the ENTITIES section as lists of pairs."""
    header, entities = {}, []
    section, k, n = None, 0, len(pairs)
    while k < n:
        code, value = pairs[k]
        if code == 0 and value == "SECTION" and k + 1 < n:
            section = pairs[k + 1][1]
            k += 2
            continue
        if code == 0 and value == "ENDSEC":
            section = None
        elif section == "HEADER" and code == 9:
            if k + 1 < n:
                header[value] = pairs[k + 1][1]
        elif section == "ENTITIES" and code == 0 and value not in ("ENDSEC", "EOF"):
            ent = [(code, value)]
            k += 1
            while k < n and pairs[k][0] != 0:
                ent.append(pairs[k])
                k += 1
            entities.append(ent)
            continue
        k += 1
    return header, entities


def _values(ent, code):
    return [v for c, v in ent if c == code]


def _float(ent, code, default=None):
    v = _values(ent, code)
    if not v:
        if default is None:
            raise OutlineError(f"DXF {ent[0][1]} entity without group code {code}")
        return default
    return float(v[0])


def _arc_points(c, r, a0, a1):
    """Points of the CCW arc of centre c, radius r from angle a0 to a1 (rad), ends included."""
    sweep = a1 - a0
    m = max(1, int(math.ceil(abs(sweep) / math.radians(ARC_STEP_DEG) - 1e-9)))
    t = a0 + sweep * np.arange(m + 1) / m
    return np.column_stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t)])


def _bulge_points(p, q, bulge):
    """Arc from p to q with bulge b = tan(φ/4) (φ the included angle, CCW if b > 0), ends
    included; a straight segment for b = 0."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    if bulge == 0.0:
        return np.array([p, q])
    phi = 4.0 * math.atan(bulge)
    chord = q - p
    L = float(np.linalg.norm(chord))
    r = L / (2.0 * math.sin(abs(phi) / 2.0))
    # centre: from the chord midpoint along its left normal by (L/2) cot(φ/2)
    normal = np.array([-chord[1], chord[0]]) / L
    c = 0.5 * (p + q) + normal * (L / 2.0) / math.tan(phi / 2.0)
    a0 = math.atan2(p[1] - c[1], p[0] - c[0])
    pts = _arc_points(c, r, a0, a0 + phi)
    pts[0], pts[-1] = p, q
    return pts


def _polyline(vertices, bulges, closed):
    """Vertices of a polyline with bulges (one per vertex, to the next), arcs as chords."""
    n = len(vertices)
    out = []
    last = n if closed else n - 1
    for k in range(last):
        seg = _bulge_points(vertices[k], vertices[(k + 1) % n], bulges[k])
        out.extend(map(tuple, seg[:-1]))
    if not closed:
        out.append(tuple(vertices[-1]))
    return out


def read_dxf_outline(path, layer=None, units=None) -> np.ndarray:
    """The closed ply outline of an ASCII DXF file, in mm (a counter-clockwise (n, 2) array).

    Reads, on ``layer`` if given (case-insensitive, otherwise every layer): LWPOLYLINE and
    POLYLINE…VERTEX…SEQEND (closed: flag 70 bit 1, or last point = first; bulges 42 become
    arcs), CIRCLE, and LINE/ARC entities chained end to end (ends meeting within 1e-9 of the
    drawing's extent). Exactly one closed outline must result. ``units`` is the unit of the
    drawing ("mm", "cm", "m", "in", "ft"); if the header's $INSUNITS names another unit the
    outline is refused, if neither gives one, mm is assumed. Raises :class:`OutlineError`."""
    path = Path(path)
    if not path.is_file():
        raise OutlineError(f"DXF file not found: {path}")
    header, entities = _entities(_dxf_pairs(path))
    code = header.get("$INSUNITS")
    file_unit = None
    if code is not None:
        try:
            code = int(code)
        except ValueError:
            code = -1
        if code not in DXF_INSUNITS:
            raise OutlineError(f"DXF file {path}: unsupported drawing unit $INSUNITS = {code} "
                               f"(known: 0 unitless, 1 in, 2 ft, 4 mm, 5 cm, 6 m)")
        file_unit = DXF_INSUNITS[code]
    if units is not None and units not in UNITS:
        raise OutlineError(f"outline units must be one of {', '.join(UNITS)}, got {units!r}")
    if units is not None and file_unit is not None and units != file_unit:
        raise OutlineError(f"DXF file {path} is drawn in {file_unit} ($INSUNITS = {code}) but "
                           f"the scene says units = {units!r}")
    if file_unit not in (None, "mm") and units is None:
        raise OutlineError(f"DXF file {path} is drawn in {file_unit} ($INSUNITS = {code}); scene "
                           f"coordinates are mm: set units = {file_unit!r} to convert it")
    scale = UNITS[units or file_unit or "mm"]

    want = None if layer is None else layer.upper()
    closed, pieces, k = [], [], 0
    while k < len(entities):
        ent = entities[k]
        kind = ent[0][1]
        on_layer = want is None or (_values(ent, 8) or ["0"])[0].upper() == want
        if kind == "POLYLINE":
            verts = []
            k += 1
            while k < len(entities) and entities[k][0][1] == "VERTEX":
                verts.append(entities[k])
                k += 1
            k += 1 if k < len(entities) and entities[k][0][1] == "SEQEND" else 0
            if on_layer and verts:
                flags = int(_float(ent, 70, 0.0))
                xy = [(_float(v, 10), _float(v, 20)) for v in verts]
                bulges = [_float(v, 42, 0.0) for v in verts]
                _add_polyline(xy, bulges, bool(flags & 1), closed, pieces)
            continue
        if on_layer:
            if kind == "LWPOLYLINE":
                xs, ys = _values(ent, 10), _values(ent, 20)
                bulges, b_at = [0.0] * len(xs), -1
                for c, v in ent:  # a bulge belongs to the vertex before it
                    if c == 10:
                        b_at += 1
                    elif c == 42 and b_at >= 0:
                        bulges[b_at] = float(v)
                flags = int(_float(ent, 70, 0.0))
                _add_polyline(list(zip(map(float, xs), map(float, ys))), bulges, bool(flags & 1),
                              closed, pieces)
            elif kind == "CIRCLE":
                c, r = (_float(ent, 10), _float(ent, 20)), _float(ent, 40)
                closed.append(_arc_points(c, r, 0.0, 2.0 * math.pi)[:-1])
            elif kind == "LINE":
                pieces.append(np.array([[_float(ent, 10), _float(ent, 20)],
                                        [_float(ent, 11), _float(ent, 21)]]))
            elif kind == "ARC":
                c, r = (_float(ent, 10), _float(ent, 20)), _float(ent, 40)
                a0, a1 = math.radians(_float(ent, 50)), math.radians(_float(ent, 51))
                if a1 <= a0:
                    a1 += 2.0 * math.pi
                pieces.append(_arc_points(c, r, a0, a1))
        k += 1
    closed.extend(_chain(pieces, path))
    where = f"DXF file {path}" + (f" layer {layer!r}" if layer is not None else "")
    if not closed:
        raise OutlineError(f"{where}: no closed outline (LWPOLYLINE, POLYLINE, CIRCLE or a "
                           f"closed chain of LINE/ARC)")
    if len(closed) > 1:
        raise OutlineError(f"{where}: {len(closed)} closed outlines; put the ply's outline alone "
                           f"on a layer and name it with layer = \"...\"")
    return check_outline(np.asarray(closed[0], dtype=float) * scale, where=f"outline of {where}")


def _add_polyline(xy, bulges, flag_closed, closed, pieces):
    if len(xy) >= 2 and not flag_closed and xy[0] == xy[-1]:
        xy, bulges, flag_closed = xy[:-1], bulges[:-1], True
    pts = np.asarray(_polyline(xy, bulges, flag_closed), dtype=float)
    (closed if flag_closed else pieces).append(pts)


def _chain(pieces, path):
    """Join open pieces (point arrays) whose ends meet into closed loops; refuse open ends."""
    if not pieces:
        return []
    allp = np.vstack(pieces)
    tol = CHAIN_TOL * max(1.0, float(np.ptp(allp, axis=0).max()), float(np.abs(allp).max()))
    pieces = [np.asarray(p, float) for p in pieces]
    loops = []
    while pieces:
        chain = pieces.pop(0)
        while True:
            if len(chain) > 2 and np.linalg.norm(chain[-1] - chain[0]) <= tol:
                loops.append(chain[:-1])
                break
            for m, p in enumerate(pieces):
                if np.linalg.norm(p[0] - chain[-1]) <= tol:
                    chain = np.vstack([chain, p[1:]])
                elif np.linalg.norm(p[-1] - chain[-1]) <= tol:
                    chain = np.vstack([chain, p[::-1][1:]])
                else:
                    continue
                del pieces[m]
                break
            else:
                gap = float(np.linalg.norm(chain[-1] - chain[0]))
                raise OutlineError(f"DXF file {path}: open outline: the chain of lines/arcs from "
                                   f"{chain[0].tolist()} ends at {chain[-1].tolist()}, {gap:.4g} "
                                   f"drawing units from its start")
    return loops
