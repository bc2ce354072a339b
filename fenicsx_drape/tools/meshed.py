r"""Meshed rigid tools: any tool given as a triangulated surface (gmsh .msh via meshio, or
arrays) with outward normals (conventions: :mod:`fenicsx_drape.tools`).

The closest triangle is found exactly by a bounding-volume hierarchy over the triangles
(median split, numba), descended nearest child first with the subtrees farther than the best
distance so far pruned, and the exact point–triangle projection
(:func:`fenicsx_drape.physics.geometry.closest_barycentric`). The sign comes from the
angle-weighted pseudo-normal of the closest feature (face, edge or vertex; Bærentzen & Aanæs
2005), exact for a closed, consistently oriented surface. For the solver's loop,
``neighbours(points, radius)`` builds Verlet lists (every triangle within ``radius``, same BVH)
and ``query(points, neighbours)`` evaluates over them only; rebuild them when a node has moved
by more than the skin. (A k-nearest-centroid search with scipy's cKDTree was tried first: its
exactness bound, the k-th centroid distance minus the largest triangle radius, fails for every
point farther than a triangle size from the surface and on graded meshes, and with its
ball-search fallback it was 3–8× slower than the BVH.)
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import numba
import numpy as np

from fenicsx_drape.physics.geometry import closest_barycentric
from fenicsx_drape.tools.checks import ON_SURFACE, query_points, translation_vector


class ToolMeshError(ValueError):
    """A tool surface mesh is missing, unreadable, degenerate or wrongly oriented."""


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p and its feature (see :func:`closest_barycentric`)."""
    wa, wb, wc, feature = closest_barycentric(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
    return (wa * ax + wb * bx + wc * cx, wa * ay + wb * by + wc * cy, wa * az + wb * bz + wc * cz,
            feature)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _finish(i, px, py, pz, best, bt, bf, bqx, bqy, bqz, T, tri_edges, fn, en, vn, g, n, q, tri):
    """Write the result of point i from its closest triangle bt, feature bf, point bq."""
    tri[i] = bt
    if bt < 0:
        g[i] = np.inf
        n[i, 0] = n[i, 1] = n[i, 2] = 0.0
        q[i, 0] = q[i, 1] = q[i, 2] = np.nan
        return
    d = math.sqrt(best)
    if bf == 0:
        Nx, Ny, Nz = fn[bt, 0], fn[bt, 1], fn[bt, 2]
    elif bf <= 3:
        v = T[bt, bf - 1]
        Nx, Ny, Nz = vn[v, 0], vn[v, 1], vn[v, 2]
    else:
        e = tri_edges[bt, bf - 4]
        Nx, Ny, Nz = en[e, 0], en[e, 1], en[e, 2]
    s = (px - bqx) * Nx + (py - bqy) * Ny + (pz - bqz) * Nz
    gi = d if s >= 0.0 else -d
    g[i] = gi
    if d > ON_SURFACE:
        n[i, 0], n[i, 1], n[i, 2] = (px - bqx) / gi, (py - bqy) / gi, (pz - bqz) / gi
    else:
        ln = math.sqrt(Nx * Nx + Ny * Ny + Nz * Nz)
        n[i, 0], n[i, 1], n[i, 2] = Nx / ln, Ny / ln, Nz / ln
    q[i, 0], q[i, 1], q[i, 2] = bqx, bqy, bqz


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _closest_in_list(px, py, pz, j0, j1, idx, V, T):
    """Closest point of p over the triangles idx[j0:j1]: (d², triangle, feature, q) with
    triangle −1 when the list is empty."""
    best = np.inf
    bt = -1
    bf = 0
    bqx = bqy = bqz = 0.0
    for j in range(j0, j1):
        t = idx[j]
        a, b, c = T[t, 0], T[t, 1], T[t, 2]
        qx, qy, qz, f = _closest_on_triangle(px, py, pz, V[a, 0], V[a, 1], V[a, 2],
                                             V[b, 0], V[b, 1], V[b, 2],
                                             V[c, 0], V[c, 1], V[c, 2])
        d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
        if d2 < best:
            best, bt, bf, bqx, bqy, bqz = d2, t, f, qx, qy, qz
    return best, bt, bf, bqx, bqy, bqz


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _mesh_gap(X, off, idx, V, T, tri_edges, fn, en, vn, g, n, q, tri):
    """Closest point of each X[i] over the triangles idx[off[i]:off[i+1]] (a Verlet list):
    fills g (signed by the pseudo-normal of the closest feature), n, q and tri (the closest
    triangle). A point with no candidate gets g = +inf, n = 0, q = nan, tri = −1."""
    for i in range(X.shape[0]):
        px, py, pz = X[i, 0], X[i, 1], X[i, 2]
        best, bt, bf, bqx, bqy, bqz = _closest_in_list(px, py, pz, off[i], off[i + 1], idx, V, T)
        _finish(i, px, py, pz, best, bt, bf, bqx, bqy, bqz, T, tri_edges, fn, en, vn, g, n, q, tri)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _mesh_gap_at_nodes(x, nodes, t0, t1, t2, off, idx, V, T, tri_edges, fn, en, vn, g, n, q,
                       tri):
    """:func:`_mesh_gap` for the nodes ``nodes`` of the flat position vector x (3N,), read in
    place and moved into the mesh's frame by −(t0, t1, t2) (the tool's translation)."""
    for c in range(nodes.shape[0]):
        i = 3 * nodes[c]
        px, py, pz = x[i] - t0, x[i + 1] - t1, x[i + 2] - t2
        best, bt, bf, bqx, bqy, bqz = _closest_in_list(px, py, pz, off[c], off[c + 1], idx, V, T)
        _finish(c, px, py, pz, best, bt, bf, bqx, bqy, bqz, T, tri_edges, fn, en, vn, g, n, q, tri)


_LEAF = 4


@numba.njit(cache=True, fastmath=True)
def _bvh_build(tlo, thi, cen):
    """Bounding-volume hierarchy over triangles (median split of the centroids along the
    longest axis, leaves of <= _LEAF triangles). Returns node boxes (nn, 6), children
    (nn, 2) (−1 for a leaf), leaf ranges (nn, 2) into ``order``, and ``order``."""
    M = cen.shape[0]
    cap = 2 * M + 1
    box = np.empty((cap, 6))
    child = np.full((cap, 2), -1, dtype=np.int64)
    rng = np.zeros((cap, 2), dtype=np.int64)
    order = np.arange(M)
    stack = np.empty((cap, 3), dtype=np.int64)
    stack[0, 0], stack[0, 1], stack[0, 2] = 0, 0, M
    sp = 1
    nn = 1
    while sp > 0:
        sp -= 1
        node, s, e = stack[sp, 0], stack[sp, 1], stack[sp, 2]
        for k in range(3):
            box[node, k] = np.inf
            box[node, 3 + k] = -np.inf
        clo = np.full(3, np.inf)
        chi = np.full(3, -np.inf)
        for j in range(s, e):
            t = order[j]
            for k in range(3):
                box[node, k] = min(box[node, k], tlo[t, k])
                box[node, 3 + k] = max(box[node, 3 + k], thi[t, k])
                clo[k] = min(clo[k], cen[t, k])
                chi[k] = max(chi[k], cen[t, k])
        rng[node, 0], rng[node, 1] = s, e
        if e - s <= _LEAF:
            continue
        ax = 0
        for k in range(1, 3):
            if chi[k] - clo[k] > chi[ax] - clo[ax]:
                ax = k
        sub = order[s:e].copy()
        key = np.empty(e - s)
        for j in range(e - s):
            key[j] = cen[sub[j], ax]
        srt = np.argsort(key, kind="mergesort")
        for j in range(e - s):
            order[s + j] = sub[srt[j]]
        mid = (s + e) // 2
        child[node, 0], child[node, 1] = nn, nn + 1
        stack[sp, 0], stack[sp, 1], stack[sp, 2] = nn, s, mid
        stack[sp + 1, 0], stack[sp + 1, 1], stack[sp + 1, 2] = nn + 1, mid, e
        sp += 2
        nn += 2
    return box[:nn].copy(), child[:nn].copy(), rng[:nn].copy(), order


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _box_d2(nodes, k, px, py, pz):
    dx = max(nodes[k, 0] - px, 0.0, px - nodes[k, 3])
    dy = max(nodes[k, 1] - py, 0.0, py - nodes[k, 4])
    dz = max(nodes[k, 2] - pz, 0.0, pz - nodes[k, 5])
    return dx * dx + dy * dy + dz * dz


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _leaf_closest(px, py, pz, TV, j):
    """Closest point of triangle j of the leaf-ordered vertex table TV (M, 9)."""
    return _closest_on_triangle(px, py, pz, TV[j, 0], TV[j, 1], TV[j, 2], TV[j, 3], TV[j, 4],
                                TV[j, 5], TV[j, 6], TV[j, 7], TV[j, 8])


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _bvh_gap(X, nodes, TV, order, T, tri_edges, fn, en, vn, g, n, q, tri):
    """Exact closest triangle of every point by a branch-and-bound descent of the BVH
    (nearer child first, subtrees farther than the best distance pruned). nodes (nn, 10):
    box (6), children (2, −1 for a leaf), leaf range (2) into the leaf-ordered TV/order."""
    snode = np.empty(128, dtype=np.int64)
    sd2 = np.empty(128)
    for i in range(X.shape[0]):
        px, py, pz = X[i, 0], X[i, 1], X[i, 2]
        best = np.inf
        bj = -1
        bf = 0
        bqx = bqy = bqz = 0.0
        snode[0] = 0
        sd2[0] = _box_d2(nodes, 0, px, py, pz)
        sp = 1
        while sp > 0:
            sp -= 1
            k = snode[sp]
            if sd2[sp] >= best:
                continue
            if nodes[k, 6] < 0.0:
                for j in range(int(nodes[k, 8]), int(nodes[k, 9])):
                    qx, qy, qz, f = _leaf_closest(px, py, pz, TV, j)
                    d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
                    if d2 < best:
                        best, bj, bf, bqx, bqy, bqz = d2, j, f, qx, qy, qz
                continue
            c0, c1 = int(nodes[k, 6]), int(nodes[k, 7])
            d0 = _box_d2(nodes, c0, px, py, pz)
            d1 = _box_d2(nodes, c1, px, py, pz)
            if d0 > d1:                       # push the farther child first
                c0, c1, d0, d1 = c1, c0, d1, d0
            if d1 < best:
                snode[sp], sd2[sp] = c1, d1
                sp += 1
            if d0 < best:
                snode[sp], sd2[sp] = c0, d0
                sp += 1
        bt = order[bj] if bj >= 0 else -1
        _finish(i, px, py, pz, best, bt, bf, bqx, bqy, bqz, T, tri_edges, fn, en, vn, g, n, q, tri)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _bvh_range(X, r2, nodes, TV, order, off, idx, fill):
    """Triangles within sqrt(r2) of each point (exact point–triangle distance). First pass
    (fill False): counts into off[i + 1]; second pass: writes idx[off[i]:off[i+1]]."""
    snode = np.empty(128, dtype=np.int64)
    for i in range(X.shape[0]):
        px, py, pz = X[i, 0], X[i, 1], X[i, 2]
        m = off[i] if fill else 0
        snode[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            k = snode[sp]
            if _box_d2(nodes, k, px, py, pz) > r2:
                continue
            if nodes[k, 6] >= 0.0:
                snode[sp] = int(nodes[k, 6])
                snode[sp + 1] = int(nodes[k, 7])
                sp += 2
                continue
            for j in range(int(nodes[k, 8]), int(nodes[k, 9])):
                qx, qy, qz, f = _leaf_closest(px, py, pz, TV, j)
                if (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2 <= r2:
                    if fill:
                        idx[m] = order[j]
                    m += 1
        if not fill:
            off[i + 1] = m


def read_surface_mesh(path):
    """(vertices (N, 3), triangles (M, 3)) of a surface mesh file (gmsh .msh and anything else
    meshio reads; gmsh itself if meshio is missing). Quads are split in two triangles."""
    path = Path(path)
    if not path.is_file():
        raise ToolMeshError(f"tool mesh file not found: {path}")
    try:
        import meshio
    except ImportError:                               # pragma: no cover (meshio is a dependency)
        meshio = None
    if meshio is not None:
        msg = io.StringIO()
        try:   # meshio 5.0 prints a blank line on reading MSH 4.1, and on an unreadable
            # file prints an error and calls sys.exit(1): keep both quiet, turn them to errors
            with contextlib.redirect_stdout(msg), contextlib.redirect_stderr(msg):
                m = meshio.read(path)
        except (Exception, SystemExit) as exc:  # meshio raises many types for unreadable files
            why = " ".join(msg.getvalue().split()) or str(exc)
            raise ToolMeshError(f"tool mesh file {path} could not be read: {why}") from None
        blocks = []
        for c in m.cells:
            if c.type == "triangle":
                blocks.append(np.asarray(c.data))
            elif c.type == "quad":
                d = np.asarray(c.data)
                blocks += [d[:, [0, 1, 2]], d[:, [0, 2, 3]]]
        if not blocks:
            raise ToolMeshError(f"tool mesh file {path} has no triangles "
                                "(a tool is a surface mesh)")
        return np.asarray(m.points, dtype=float), np.concatenate(blocks).astype(np.int64)
    return _read_with_gmsh(path)                      # pragma: no cover


def _read_with_gmsh(path):                            # pragma: no cover (meshio fallback)
    from fenicsx_drape.model.plies import gmsh_session

    try:
        with gmsh_session() as gmsh:
            gmsh.model.add("fenicsx_drape_tool_read")
            try:
                gmsh.merge(str(path))
                tags, xyz, _ = gmsh.model.mesh.getNodes()
                _, nodes = gmsh.model.mesh.getElementsByType(2)
            finally:
                gmsh.model.remove()
    except Exception as exc:
        raise ToolMeshError(f"tool mesh file {path} could not be read by gmsh: {exc}") from None
    tags = np.asarray(tags, dtype=np.int64)
    lookup = np.full(tags.max() + 1, -1, dtype=np.int64)
    lookup[tags] = np.arange(tags.size)
    return (np.asarray(xyz, dtype=float).reshape(-1, 3),
            lookup[np.asarray(nodes, dtype=np.int64).reshape(-1, 3)])


class MeshedTool:
    """A rigid tool given by a triangulated surface whose normals point out of the material.

    ``MeshedTool(vertices, triangles)`` or ``MeshedTool.from_file("punch.msh")``. Coincident
    vertices (within 1e-9 of the extent) are merged, unused ones dropped. Checked on
    construction: no degenerate triangles, every edge in at most two triangles, **consistent
    orientation** (two triangles sharing an edge traverse it in opposite directions), and for
    every closed component a positive enclosed volume (normals outward); ``flip=True``
    reverses all triangles first (for a mesh known to have inward normals). Open surfaces are
    accepted (``closed`` is False): there the sign of g near a free edge is that of the
    nearest triangle's side.

    The tool moves by ``translate(d)``; ``position`` is the current translation.
    """

    def __init__(self, vertices, triangles, name="tool", translation=(0.0, 0.0, 0.0), flip=False,
                 source=None):
        self.name = str(name)
        self._source = f" ({source})" if source else ""
        V = np.asarray(vertices, dtype=float)
        T = np.asarray(triangles, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] not in (2, 3) or T.ndim != 2 or T.shape[1] != 3 or T.size == 0:
            raise ToolMeshError(f"tool {self.name}{self._source}: need vertices (N, 3) and "
                                f"triangles (M, 3), got {V.shape} and {T.shape}")
        if V.shape[1] == 2:
            V = np.column_stack([V, np.zeros(len(V))])
        if T.min() < 0 or T.max() >= len(V):
            raise ToolMeshError(f"tool {self.name}{self._source}: triangle vertex index "
                                "out of range")
        if flip:
            T = T[:, [0, 2, 1]]
        V, T = _merge_vertices(V, T)
        self.vertices = np.ascontiguousarray(V)
        self.triangles = np.ascontiguousarray(T)
        self._translation = translation_vector(translation)
        self._prepare()

    @classmethod
    def from_file(cls, path, name=None, translation=(0.0, 0.0, 0.0), flip=False):
        """Read a surface mesh (gmsh .msh, …) — see :func:`read_surface_mesh`."""
        V, T = read_surface_mesh(path)
        return cls(V, T, name=name or Path(path).stem, translation=translation, flip=flip,
                   source=str(path))

    # ------------------------------------------------------------------------ construction
    def _prepare(self):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        V, T = self.vertices, self.triangles
        who = f"tool {self.name}{self._source}"
        a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
        cr = np.cross(b - a, c - a)
        area2 = np.linalg.norm(cr, axis=1)
        ext = float(np.ptp(V, axis=0).max())
        bad = np.flatnonzero(area2 <= 1e-14 * max(ext, 1.0) ** 2)
        if bad.size:
            raise ToolMeshError(f"{who}: {bad.size} degenerate (zero-area) triangles, "
                                f"e.g. #{bad[0]}")
        fn = cr / area2[:, None]
        # edges: directed (T[:, k], T[:, k+1]); undirected key and direction
        e0 = T.reshape(-1)
        e1 = T[:, [1, 2, 0]].reshape(-1)
        lo, hi = np.minimum(e0, e1), np.maximum(e0, e1)
        key = lo * len(V) + hi
        uniq, inv, count = np.unique(key, return_inverse=True, return_counts=True)
        if count.max() > 2:
            k = np.flatnonzero(count > 2)
            raise ToolMeshError(f"{who}: {k.size} non-manifold edges (in more than two triangles)")
        forward = (e0 < e1).astype(np.int64)
        nfw = np.bincount(inv, weights=forward, minlength=uniq.size)
        twice = np.flatnonzero((count == 2) & (nfw != 1))
        if twice.size:
            tris = np.flatnonzero(inv == twice[0]) // 3
            raise ToolMeshError(
                f"{who}: inconsistent orientation: {twice.size} edges are traversed in the same "
                f"direction by both of their triangles (e.g. triangles {tris[0]} and {tris[1]}); "
                "orient all triangles so that their normals (b − a) × (c − a) point out "
                "of the tool material")
        # components, closedness, enclosed volume
        M = len(T)
        tri_of_edge = np.arange(3 * M) // 3
        order = np.argsort(inv, kind="stable")
        inv_s = inv[order]
        pair = np.flatnonzero(inv_s[1:] == inv_s[:-1])
        ta, tb = tri_of_edge[order[pair]], tri_of_edge[order[pair + 1]]
        adj = coo_matrix((np.ones(ta.size), (ta, tb)), shape=(M, M))
        ncomp, label = connected_components(adj, directed=False)
        boundary_tris = tri_of_edge[np.flatnonzero(count[inv] == 1)]
        open_comp = np.zeros(ncomp, dtype=bool)
        open_comp[label[boundary_tris]] = True
        vol = np.bincount(label, weights=np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0,
                          minlength=ncomp)
        inward = np.flatnonzero(~open_comp & (vol <= 0.0))
        if inward.size:
            raise ToolMeshError(
                f"{who}: the normals of {inward.size} closed surface(s) point into the tool "
                f"material (enclosed volume {vol[inward[0]]:.6g} mm³ <= 0); outward normals are "
                "required (flip=True reverses every triangle)")
        self.closed = not open_comp.any()
        self.components = int(ncomp)
        self.enclosed_volume = float(vol[~open_comp].sum())
        # pseudo-normals: edges (sum of the two face normals), vertices (angle-weighted)
        en = np.zeros((uniq.size, 3))
        np.add.at(en, inv, np.repeat(fn, 3, axis=0))
        en /= np.linalg.norm(en, axis=1)[:, None]
        vn = np.zeros((len(V), 3))
        for k in range(3):
            p0 = V[T[:, k]]
            u = V[T[:, (k + 1) % 3]] - p0
            w = V[T[:, (k + 2) % 3]] - p0
            cosang = (np.einsum("ij,ij->i", u, w)
                      / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1)))
            ang = np.arccos(np.clip(cosang, -1.0, 1.0))
            np.add.at(vn, T[:, k], ang[:, None] * fn)
        ln = np.linalg.norm(vn, axis=1)
        if np.any(ln == 0.0):
            raise ToolMeshError(f"{who}: a vertex pseudo-normal vanishes (folded surface)")
        vn /= ln[:, None]
        self._fn = np.ascontiguousarray(fn)
        self._en = np.ascontiguousarray(en)
        self._vn = np.ascontiguousarray(vn)
        self._tri_edges = np.ascontiguousarray(inv.reshape(M, 3).astype(np.int64))
        cen = (a + b + c) / 3.0
        tlo = np.minimum(np.minimum(a, b), c)
        thi = np.maximum(np.maximum(a, b), c)
        box, child, rng, order = _bvh_build(tlo, thi, np.ascontiguousarray(cen))
        # one row per node, vertices in leaf order: fewer cache misses per query
        self._nodes = np.ascontiguousarray(np.column_stack([box, child, rng]).astype(np.float64))
        self._TV = np.ascontiguousarray(V[T[order]].reshape(M, 9))
        self._order = np.ascontiguousarray(order)
        self._box = np.array([V.min(axis=0), V.max(axis=0)])

    # ------------------------------------------------------------------------ motion
    @property
    def position(self) -> np.ndarray:
        return self._translation.copy()

    def set_position(self, p):
        a = np.asarray(p, dtype=float)
        self._translation = (np.array([*self._translation[:2], float(a)]) if a.ndim == 0
                             else translation_vector(a))

    def translate(self, d):
        self._translation = self._translation + translation_vector(d)
        return self

    # ------------------------------------------------------------------------ queries
    def bbox(self) -> np.ndarray:
        return self._box + self._translation

    def candidates(self, points, radius):
        """Indices of the points within ``radius`` of the bounding box (a superset of the
        points within ``radius`` of the surface)."""
        X = query_points(points)
        lo, hi = self.bbox()
        d = np.maximum(np.maximum(lo - X, 0.0), X - hi)
        return np.flatnonzero(np.einsum("ij,ij->i", d, np.maximum(d, 0.0)) < float(radius) ** 2)

    def neighbours(self, points, radius):
        """Verlet lists: (offsets, triangles), the triangles of point i being
        triangles[offsets[i]:offsets[i+1]] — every triangle within ``radius`` of the point
        (exact distance, BVH range search). Pass them to :meth:`query` while the points have
        moved by less than a skin s since: the result is then exact for every point within
        radius − s of the surface (a point with an empty list gets g = +inf)."""
        X = query_points(points)
        r = float(radius)
        if not (math.isfinite(r) and r >= 0.0):
            raise ValueError(f"search radius must be a finite length >= 0, got {radius!r}")
        Xl = np.ascontiguousarray(X - self._translation)
        off = np.zeros(X.shape[0] + 1, dtype=np.int64)
        idx = np.zeros(0, dtype=np.int64)
        args = (self._nodes, self._TV, self._order)
        _bvh_range(Xl, r * r, *args, off, idx, False)
        np.cumsum(off, out=off)
        idx = np.empty(int(off[-1]), dtype=np.int64)
        _bvh_range(Xl, r * r, *args, off, idx, True)
        return off, idx

    def query(self, points, neighbours=None):
        """(g, n, closest, triangle) for the query points (n, 3). Without ``neighbours``: the
        exact closest triangle of every point (bounding-volume hierarchy, branch and bound).
        With ``neighbours`` (from :meth:`neighbours`): the closest of those triangles only."""
        X = query_points(points)
        m = X.shape[0]
        g, n, q = np.empty(m), np.empty((m, 3)), np.empty((m, 3))
        tri = np.empty(m, dtype=np.int64)
        Xl = np.ascontiguousarray(X - self._translation)
        args = (self.vertices, self.triangles, self._tri_edges, self._fn, self._en, self._vn)
        if neighbours is not None:
            off, idx = neighbours
            off = np.ascontiguousarray(off, dtype=np.int64)
            if off.shape != (m + 1,):
                raise ValueError(f"neighbours were built for {off.size - 1} points, not {m}")
            _mesh_gap(Xl, off, np.ascontiguousarray(idx, dtype=np.int64), *args, g, n, q, tri)
        elif m:
            _bvh_gap(Xl, self._nodes, self._TV, self._order, *args[1:], g, n, q, tri)
        q += self._translation
        return g, n, q, tri

    def gap(self, points, neighbours=None):
        """(g, n, closest) for the query points (n, 3); see :meth:`query`."""
        return self.query(points, neighbours)[:3]

    def gap_at_nodes(self, x, nodes, g, n, neighbours=None):
        """g and n of :meth:`gap` for the nodes ``nodes`` of the flat position vector x (3N,),
        written into g (m,) and n (m, 3): the solver's per-step query over the Verlet lists
        ``neighbours`` (:meth:`neighbours`, built for these nodes), the positions read in place
        (closest points and triangles go to scratch arrays kept between calls, grown to the
        largest node count asked for: one tool serves several plies). Without ``neighbours``:
        the tree search of :meth:`query`."""
        if neighbours is None:
            g[:], n[:] = self.query(np.asarray(x).reshape(-1, 3)[nodes])[:2]
            return
        off, idx = neighbours
        m = nodes.shape[0]
        if off.shape != (m + 1,):
            raise ValueError(f"neighbours were built for {off.size - 1} points, not {m}")
        scratch = getattr(self, "_scratch", None)
        if scratch is None or scratch[1].shape[0] < m:
            scratch = self._scratch = (np.empty((m, 3)), np.empty(m, dtype=np.int64))
        t = self._translation
        _mesh_gap_at_nodes(x, nodes, float(t[0]), float(t[1]), float(t[2]), off, idx,
                           self.vertices, self.triangles, self._tri_edges, self._fn, self._en,
                           self._vn, g, n, scratch[0][:m], scratch[1][:m])


def _merge_vertices(V, T):
    """Merge coincident vertices (distance <= 1e-9 × extent) and drop unused ones."""
    from scipy.spatial import cKDTree

    ext = max(float(np.ptp(V, axis=0).max()), 1.0)
    rep = np.arange(len(V))
    pairs = cKDTree(V).query_pairs(1e-9 * ext, output_type="ndarray")
    if len(pairs):
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(V), len(V)))
        _, rep = connected_components(g, directed=False)
    T = rep[T]
    used = np.unique(T)
    new = np.full(rep.max() + 1, -1, dtype=np.int64)
    new[used] = np.arange(used.size)
    first = np.full(rep.max() + 1, -1, dtype=np.int64)
    first[rep[::-1]] = np.arange(len(V))[::-1]        # one representative vertex per class
    return V[first[used]], new[T]

