r"""Measures of a deformed ply: mesh helpers, draw-in, meridians, shear symmetry, wrinkles,
flange waves, the punch curve (definitions: :mod:`fenicsx_drape.post`)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from fenicsx_drape.post.reading import ResultError

#: name of the per-node wrinkle field (|deviation|, mm) in the files written here
WRINKLE_FIELD = "wrinkle_amplitude"
#: fit radius of the wrinkle indicator in mesh sizes (median nearest-node distance)
FIT_RADIUS_MESH_SIZES = 4.0
MERIDIAN_ANGLES = (0.0, 45.0)


# ============================================================================== mesh helpers

def linear_triangles(cells):
    """3-node triangles of a mesh of 3- or 6-node triangles, and the parent cell of each.

    6-node triangles (dolfinx/VTK order: vertices 0, 1, 2, then the mid-side nodes of edges
    (1, 2), (0, 2), (0, 1)) are split into (0, 5, 4), (5, 1, 3), (4, 3, 2), (3, 4, 5)."""
    cells = np.asarray(cells, dtype=np.int64)
    if cells.shape[1] == 3:
        return cells, np.arange(cells.shape[0])
    if cells.shape[1] != 6:
        raise ValueError(f"triangles of 3 or 6 nodes expected, got {cells.shape[1]}")
    sub = np.array([[0, 5, 4], [5, 1, 3], [4, 3, 2], [3, 4, 5]])
    tri = cells[:, sub].reshape(-1, 3)
    return tri, np.repeat(np.arange(cells.shape[0]), 4)


def boundary_loop(cells) -> np.ndarray:
    """Node indices of the longest closed boundary loop (edges of one triangle only), ordered."""
    tri, _ = linear_triangles(cells)
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    edges = uniq[count == 1]
    nbr = {}
    for a, b in edges:
        nbr.setdefault(a, []).append(b)
        nbr.setdefault(b, []).append(a)
    seen, best = set(), []
    for start in nbr:
        if start in seen:
            continue
        loop, prev, cur = [start], None, start
        seen.add(start)
        while True:
            nxt = [n for n in nbr[cur] if n != prev and (n not in seen or (n == start and len(loop) > 2))]
            if not nxt or nxt[0] == start:
                break
            prev, cur = cur, nxt[0]
            loop.append(cur)
            seen.add(cur)
        if len(loop) > len(best):
            best = loop
    return np.array(best, dtype=np.int64)


def nodal_areas(points, cells) -> np.ndarray:
    """Lumped nodal areas: one third of the area of every incident (linear) triangle."""
    tri, _ = linear_triangles(cells)
    p = np.asarray(points, dtype=float)
    a = 0.5 * np.linalg.norm(np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]]), axis=1)
    out = np.zeros(p.shape[0])
    np.add.at(out, tri.ravel(), np.repeat(a / 3.0, 3))
    return out


def mesh_size(points) -> float:
    """Median distance from a node to its nearest other node (the lattice step)."""
    p = np.asarray(points, dtype=float)
    d, _ = cKDTree(p).query(p, k=2)
    return float(np.median(d[:, 1]))


# ============================================================================== draw-in

def _outline_targets(X2):
    lo, hi = X2.min(axis=0), X2.max(axis=0)
    mx, my = 0.5 * (lo + hi)
    return {"corner_SW": (lo[0], lo[1]), "mid_S": (mx, lo[1]), "corner_SE": (hi[0], lo[1]),
            "mid_E": (hi[0], my), "corner_NE": (hi[0], hi[1]), "mid_N": (mx, hi[1]),
            "corner_NW": (lo[0], hi[1]), "mid_W": (lo[0], my)}


def draw_in(X, u, cells, center=(0.0, 0.0), targets=None) -> dict:
    r"""Draw-in of the ply outline at the corners and edge mid-points of its reference box.

    For a target P on the reference outline, u(P) is interpolated linearly on the boundary
    segment closest to P; with e_r = (P − c)/|P − c| (c = ``center``, the tool axis),

        draw-in  d = −u(P)·e_r,   tangential slip  t = u(P)·e_θ,   e_θ = e_z × e_r,

    so d > 0 when the edge moved towards the axis. Returns {"points": {name: {"reference",
    "final", "draw_in", "tangential", "in_plane"}}, "outline_reference", "outline_final",
    "max_draw_in", "min_draw_in"} (outlines: (k, 2) closed polylines, projected)."""
    X = np.asarray(X, dtype=float)
    u = np.asarray(u, dtype=float)
    loop = boundary_loop(cells)
    ring = np.append(loop, loop[0])
    A, B = X[ring[:-1], :2], X[ring[1:], :2]
    ua, ub = u[ring[:-1], :2], u[ring[1:], :2]
    c = np.asarray(center, dtype=float)
    targets = targets or _outline_targets(X[:, :2])
    pts = {}
    for name, P in targets.items():
        P = np.asarray(P, dtype=float)
        AB = B - A
        t = np.clip(np.einsum("ij,ij->i", P - A, AB) / np.maximum(np.einsum("ij,ij->i", AB, AB), 1e-300), 0, 1)
        Q = A + t[:, None] * AB
        k = int(np.argmin(np.linalg.norm(Q - P, axis=1)))
        uP = (1 - t[k]) * ua[k] + t[k] * ub[k]
        er = (P - c) / max(np.linalg.norm(P - c), 1e-300)
        et = np.array([-er[1], er[0]])
        pts[name] = {"reference": P.tolist(), "final": (P + uP).tolist(),
                     "draw_in": float(-uP @ er), "tangential": float(uP @ et),
                     "in_plane": float(np.linalg.norm(uP))}
    vals = [v["draw_in"] for v in pts.values()]
    return {"points": pts, "center": c.tolist(), "outline_reference": X[ring, :2],
            "outline_final": X[ring, :2] + u[ring, :2], "max_draw_in": max(vals),
            "min_draw_in": min(vals)}


# ============================================================================== meridians

def _locate(xy, tri, q, k=12):
    """Index of the triangle (projected points ``xy``) holding each query point (−1: none) and
    the barycentric coordinates: the k nearest centroids first, then every triangle for the
    points they miss (slivers: a steep wall seen from above)."""
    P = xy[tri]                                   # (m, 3, 2)
    cen = P.mean(axis=1)
    k = min(k, tri.shape[0])
    _, cand = cKDTree(cen).query(q, k=k)
    idx, bary = _in_triangles(P, q, cand.reshape(len(q), k))
    miss = np.flatnonzero(idx < 0)
    step = max(1, int(2e6 // tri.shape[0]))       # bounded memory: ≤ 2e6 point-triangle pairs
    for a in range(0, len(miss), step):
        sel = miss[a:a + step]
        i2, b2 = _in_triangles(P, q[sel], np.broadcast_to(np.arange(tri.shape[0]), (len(sel), tri.shape[0])))
        idx[sel], bary[sel] = i2, b2
    return idx, bary


def _in_triangles(P, q, cand):
    """First candidate triangle of each point that contains it (−1: none), barycentrics."""
    a, b, c = P[cand, 0], P[cand, 1], P[cand, 2]  # (nq, k, 2)
    v0, v1, v2 = b - a, c - a, q[:, None, :] - a
    det = v0[..., 0] * v1[..., 1] - v0[..., 1] * v1[..., 0]
    det = np.where(np.abs(det) < 1e-300, 1e-300, det)
    l1 = (v2[..., 0] * v1[..., 1] - v2[..., 1] * v1[..., 0]) / det
    l2 = (v0[..., 0] * v2[..., 1] - v0[..., 1] * v2[..., 0]) / det
    lam = np.stack([1 - l1 - l2, l1, l2], axis=-1)
    ok = lam.min(axis=-1) >= -1e-9
    first = np.where(ok.any(axis=1), ok.argmax(axis=1), -1)
    idx = np.where(first >= 0, cand[np.arange(len(q)), np.maximum(first, 0)], -1)
    bary = lam[np.arange(len(q)), np.maximum(first, 0)]
    return idx, bary


def sample_ray(x, cells, values, angle_deg, center=(0.0, 0.0), r_max=None, n=241) -> dict:
    r"""Sample a field along the ray c + r(cos φ, sin φ) in the projected current configuration.

    ``x`` (n, 3) current node positions, ``values`` per cell (DG0: the value of the containing
    cell) or per node (P1: barycentric interpolation on the containing projected triangle).
    Returns {"r", "s", "z", "value"} for the samples inside the ply, r the projected radius and
    s = Σ|x_{i+1} − x_i| the arc length along the sampled surface curve (z interpolated
    linearly). Samples outside the projected mesh are dropped (beyond the first gap, the ray
    is cut)."""
    x = np.asarray(x, dtype=float)
    tri, parent = linear_triangles(cells)
    values = np.asarray(values, dtype=float)
    c = np.asarray(center, dtype=float)
    if r_max is None:
        r_max = float(np.max(np.linalg.norm(x[:, :2] - c, axis=1)))
    r = np.linspace(0.0, r_max, n)
    phi = math.radians(angle_deg)
    q = c + r[:, None] * np.array([math.cos(phi), math.sin(phi)])
    idx, bary = _locate(x[:, :2], tri, q)
    inside = idx >= 0
    stop = np.argmin(inside) if not inside.all() else len(r)
    sel = slice(0, stop)
    idx, bary, r = idx[sel], bary[sel], r[sel]
    nodes = tri[idx]
    z = np.einsum("ij,ij->i", bary, x[nodes, 2])
    if values.shape[0] == np.asarray(cells).shape[0] and values.shape[0] != x.shape[0]:
        val = values[parent[idx]]
    else:
        val = np.einsum("ij,ij->i", bary, values[nodes])
    pts = np.column_stack([q[sel], z])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]) if len(r) else r
    return {"angle_deg": float(angle_deg), "r": r, "s": s, "z": z, "value": val}


def cell_to_nodes(x, cells, values) -> np.ndarray:
    """Area-weighted nodal average of a cell field: v_i = Σ_c A_c v_c / Σ_c A_c over the cells
    at node i (areas of the linear sub-triangles in the configuration ``x``)."""
    x = np.asarray(x, dtype=float)
    tri, parent = linear_triangles(cells)
    a = 0.5 * np.linalg.norm(np.cross(x[tri[:, 1]] - x[tri[:, 0]], x[tri[:, 2]] - x[tri[:, 0]]), axis=1)
    num, den = np.zeros(len(x)), np.zeros(len(x))
    v = np.asarray(values, dtype=float)[parent]
    for k in range(3):
        np.add.at(num, tri[:, k], a * v)
        np.add.at(den, tri[:, k], a)
    return num / np.where(den > 0, den, 1.0)


def mirror_symmetry(x, cells, gamma, axis_deg, center=(0.0, 0.0), r_max=None) -> dict:
    r"""Departure from the mirror symmetry of the shear field about a yarn axis.

    Mirroring a ply about the line through c along one of its yarn directions (angle θ) maps
    the yarn net onto itself with the angle between warp and weft changed in sign; a forming
    symmetric about that line therefore has γ(M p) = −γ(p), M the reflection
    M p = c + (2 e eᵀ − I)(p − c), e = (cos θ, sin θ). With γ the cell field averaged to the
    nodes (:func:`cell_to_nodes`; a lattice's mirror image has its diagonals flipped, so cell
    values are not comparable one to one), evaluated at the projected current nodes p with
    |p − c| ≤ r_max and at their mirror images (barycentric interpolation):

        e_sym = |γ(p) + γ(M p)|,   reported as max, 95th percentile and mean (degrees)."""
    x = np.asarray(x, dtype=float)
    tri, _ = linear_triangles(cells)
    g = cell_to_nodes(x, cells, gamma)
    c = np.asarray(center, dtype=float)
    p = x[:, :2]
    sel = np.flatnonzero(np.linalg.norm(p - c, axis=1) <= (np.inf if r_max is None else r_max))
    e = np.array([math.cos(math.radians(axis_deg)), math.sin(math.radians(axis_deg))])
    q = c + (p[sel] - c) @ (2 * np.outer(e, e) - np.eye(2)).T
    idx, bary = _locate(p, tri, q)
    ok = idx >= 0
    if not ok.any():
        return {"axis_deg": float(axis_deg), "nodes": 0}
    gm = np.einsum("ij,ij->i", bary[ok], g[tri[idx[ok]]])
    err = np.abs(g[sel][ok] + gm)
    return {"axis_deg": float(axis_deg), "r_max": r_max, "nodes": int(len(err)),
            "max": float(err.max()), "p95": float(np.percentile(err, 95)), "mean": float(err.mean())}


# ============================================================================== wrinkles

def wrinkle_indicator(points, cells=None, radius=None, tool_distance=None, band=None,
                      threshold=None, chunk=4096) -> dict:
    r"""Out-of-plane deviation of a ply from a smooth reference surface, per node.

    **Smooth surface by local quadratic regression.** For node i, take the neighbourhood
    N_i = {j : |x_j − x_i| ≤ ρ}. Its centroid x̄ and the eigenvector of the smallest eigenvalue
    of the covariance Σ_j (x_j − x̄)(x_j − x̄)ᵀ give the local normal n_i (oriented like the
    area-weighted normal of the cells at i when ``cells`` is given) and tangents t₁, t₂. In the
    frame (ξ, η, w) = ((x − x̄)·t₁, (x − x̄)·t₂, (x − x̄)·n) the least-squares quadratic

        f(ξ, η) = a₀ + a₁ξ + a₂η + a₃ξ² + a₄ξη + a₅η²,   min Σ_{j∈N_i} (w_j − f(ξ_j, η_j))²

    is the smooth surface, and the deviation of node i is its normal distance from it,

        δ_i = (w_i − f(ξ_i, η_i)) / √(1 + |∇f(ξ_i, η_i)|²).

    A quadratic (any paraboloid, cylinder-like or saddle) gives δ = 0 exactly; a sphere of
    radius R gives δ ≈ ρ⁴/(48 R³) at interior nodes (the quartic term of the sphere not fitted).

    **Length scale.** ρ = ``radius`` (default 4 × the median nearest-node distance). For a
    sinusoidal undulation A cos(2πξ/λ) the largest |δ| is ≈ A for λ ≤ ρ (gain 0.9–1.3 with
    the phase and direction of the wave on the node lattice; the overshoot comes from the
    unweighted disc window), ≈ A/2 at λ ≈ 1.5ρ, 0.2 A at 2ρ and < 0.05 A for λ ≥ 4ρ (then the
    undulation is part of the smooth shape). Wrinkles
    are resolved by the mesh only for λ ≥ 4 node steps, hence the default ρ = 4 steps. For a
    mesh-refinement study pass the same ``radius`` (mm) at every resolution: ρ fixed in mesh
    steps would change the filter with the mesh.

    **Tool as reference.** ``tool_distance`` (n,) array or callable(points) → (n,): the signed
    distance d_i of each node from the surface on which it would lie in contact (the tool
    surface offset by the plies between, d = 0 in contact, d < 0 the stack compressed by the
    penalty contact). With the lift-off d⁺ = max(d, 0), the smooth reference is the closer of
    the two surfaces: where d_i ≤ ``band`` (default ρ/4) and d⁺_i < |δ_i|, δ_i ← d⁺_i
    (``on_tool``; penetration and stack compression are the contact's report, not wrinkles).
    This removes the fit's false deviations where the tools impose a
    bend sharper than a quadratic over ρ can follow (the die fillet, radius 10 mm ≪ ρ), while a
    wrinkle resting on a tool still counts: its crests are ≈ 2A from the tool and ≈ A from the
    fit, so they report ≈ A.

    Returns {"deviation" δ (n,), "amplitude" |δ| (n,) — the field ``wrinkle_amplitude``,
    "normal" (n, 3), "radius" ρ, "mesh_size", "on_tool" (n,) bool, "threshold", "max_amplitude",
    "max_node", "max_position", "area_above_threshold", "area" (when ``cells`` is given)}.
    ``threshold`` defaults to 0.5 mm.
    """
    x = np.asarray(points, dtype=float)
    n = x.shape[0]
    h = mesh_size(x)
    rho = float(radius) if radius is not None else FIT_RADIUS_MESH_SIZES * h
    tree = cKDTree(x)
    neigh = tree.query_ball_point(x, rho)
    K = max(len(nb) for nb in neigh)
    ref_n = None
    if cells is not None:
        tri, _ = linear_triangles(cells)
        cn = np.cross(x[tri[:, 1]] - x[tri[:, 0]], x[tri[:, 2]] - x[tri[:, 0]])
        ref_n = np.zeros((n, 3))
        for k in range(3):
            np.add.at(ref_n, tri[:, k], cn)
    dev = np.zeros(n)
    normal = np.zeros((n, 3))
    for lo in range(0, n, chunk):
        ids = np.arange(lo, min(n, lo + chunk))
        m = len(ids)
        idx = np.zeros((m, K), dtype=np.int64)
        wgt = np.zeros((m, K))
        for a, i in enumerate(ids):
            nb = neigh[i]
            idx[a, :len(nb)] = nb
            idx[a, len(nb):] = i
            wgt[a, :len(nb)] = 1.0
        P = x[idx]                                            # (m, K, 3)
        cnt = wgt.sum(axis=1)
        cen = (P * wgt[..., None]).sum(axis=1) / cnt[:, None]
        D = (P - cen[:, None, :]) * np.sqrt(wgt)[..., None]
        _, vec = np.linalg.eigh(np.einsum("mki,mkj->mij", D, D))
        t1, t2, nn = vec[..., 2], vec[..., 1], vec[..., 0]   # eigh: ascending eigenvalues
        if ref_n is not None:
            nn[np.einsum("mi,mi->m", nn, ref_n[ids]) < 0] *= -1.0
        R = P - cen[:, None, :]
        xi = np.einsum("mki,mi->mk", R, t1) / rho
        eta = np.einsum("mki,mi->mk", R, t2) / rho
        w = np.einsum("mki,mi->mk", R, nn)
        V = np.stack([np.ones_like(xi), xi, eta, xi * xi, xi * eta, eta * eta], axis=-1)
        VW = V * wgt[..., None]
        A = np.einsum("mkp,mkq->mpq", VW, V) + 1e-12 * np.eye(6)
        b = np.einsum("mkp,mk->mp", VW, w)
        coef = np.linalg.solve(A, b[..., None])[..., 0]
        ri = x[ids] - cen
        s, e = np.einsum("mi,mi->m", ri, t1) / rho, np.einsum("mi,mi->m", ri, t2) / rho
        wi = np.einsum("mi,mi->m", ri, nn)
        f = coef[:, 0] + coef[:, 1] * s + coef[:, 2] * e + coef[:, 3] * s * s + coef[:, 4] * s * e + coef[:, 5] * e * e
        fx = (coef[:, 1] + 2 * coef[:, 3] * s + coef[:, 4] * e) / rho
        fy = (coef[:, 2] + coef[:, 4] * s + 2 * coef[:, 5] * e) / rho
        few = cnt < 6
        dev[ids] = np.where(few, 0.0, (wi - f) / np.sqrt(1.0 + fx * fx + fy * fy))
        normal[ids] = nn
    on_tool = np.zeros(n, dtype=bool)
    if tool_distance is not None:
        d = np.asarray(tool_distance(x) if callable(tool_distance) else tool_distance, dtype=float)
        band = rho / 4.0 if band is None else float(band)
        lift = np.maximum(d, 0.0)
        on_tool = (d <= band) & (lift < np.abs(dev))
        dev = np.where(on_tool, lift, dev)
    amp = np.abs(dev)
    thr = 0.5 if threshold is None else float(threshold)
    k = int(np.argmax(amp))
    out = {"deviation": dev, "amplitude": amp, "normal": normal, "radius": rho, "mesh_size": h,
           "band": band if tool_distance is not None else None,
           "on_tool": on_tool, "threshold": thr, "max_amplitude": float(amp[k]), "max_node": k,
           "max_position": x[k].tolist()}
    if cells is not None:
        area = nodal_areas(x, cells)
        out["area_above_threshold"] = float(area[amp > thr].sum())
        out["area"] = float(area.sum())
    return out


def flange_waves(x, u_z, radii, center=(0.0, 0.0), width=None, n_bins=72,
                 threshold=0.25) -> dict:
    r"""Waves of the flange on rings of the current configuration.

    For each ring radius R: the nodes with |r − R| ≤ width/2, r = |x − c| projected on xy,
    binned by θ = atan2(y − c_y, x − c_x) into ``n_bins`` sectors; the ring profile w(θ_i) is
    the mean rise u_z of the nodes in sector i (u_z = height above the flat blank, the flange
    lies at u_z = 0 on the die). Reported: amplitude A = ½(max w − min w), mean lift w̄,
    max w, and the crests: sectors where w is a local maximum (circularly) and exceeds
    w̄ + ``threshold`` (mm). A flat flange lifted uniformly has A = 0 and no crests; a flange
    w = a(1 + cos nθ) has A = a and n crests once the bins resolve it (n_bins ≥ 4n).
    ``width`` defaults to 1.5 × :func:`mesh_size` (so every sector holds nodes).
    Returns {"rings": [{"radius", "amplitude", "mean", "max", "crests", "sectors"}...],
    "max_amplitude", "max_crests"}; sectors without nodes are left out of the profile."""
    x = np.asarray(x, dtype=float)
    u_z = np.asarray(u_z, dtype=float)
    dx, dy = x[:, 0] - center[0], x[:, 1] - center[1]
    r, th = np.hypot(dx, dy), np.arctan2(dy, dx)
    if width is None:
        width = 1.5 * mesh_size(x)
    rings = []
    for R in radii:
        sel = np.abs(r - R) <= 0.5 * width
        b = np.floor((th[sel] + np.pi) / (2 * np.pi) * n_bins).astype(int) % n_bins
        cnt = np.bincount(b, minlength=n_bins)
        tot = np.bincount(b, weights=u_z[sel], minlength=n_bins)
        ok = cnt > 0
        if not ok.any():
            rings.append({"radius": float(R), "amplitude": 0.0, "mean": 0.0, "max": 0.0,
                          "crests": 0, "sectors": 0})
            continue
        w = tot[ok] / cnt[ok]
        mean = float(w.mean())
        crest = (w > np.roll(w, 1)) & (w >= np.roll(w, -1)) & (w > mean + threshold)
        rings.append({"radius": float(R), "amplitude": float(0.5 * (w.max() - w.min())),
                      "mean": mean, "max": float(w.max()), "crests": int(crest.sum()),
                      "sectors": int(ok.sum())})
    return {"rings": rings, "max_amplitude": max(g["amplitude"] for g in rings),
            "max_crests": max(g["crests"] for g in rings), "width": float(width),
            "threshold": float(threshold)}


def hemisphere_tool_distance(tooling, tool_positions, k, n_plies, thickness):
    r"""``tool_distance`` of ply k (0 = lowest) for :func:`wrinkle_indicator`: the punch and the
    holder lie on the stack top, the die under its bottom, so ply k is in contact with a tool
    through the plies between when d = min(g_die − (k + ½)h, g_punch − (N − k − ½)h,
    g_holder − (N − k − ½)h) = 0, g the tool's signed distance (``tool.gap``), N plies of thickness h.
    ``tool_positions``: {name: displacement 3-vector} of each tool at the frame."""
    punch, die, holder = tooling.tools()
    offs = {"punch": (n_plies - k - 0.5) * thickness, "die": (k + 0.5) * thickness,
            "holder": (n_plies - k - 0.5) * thickness}
    moved = []
    for name, tool in (("punch", punch), ("die", die), ("holder", holder)):
        tool.translate(np.asarray(tool_positions.get(name, (0.0, 0.0, 0.0)), dtype=float))
        moved.append((tool, offs[name]))

    def dist(x):
        return np.min([tool.gap(x)[0] - off for tool, off in moved], axis=0)
    return dist



def punch_curve(results, tool="punch"):
    """(stroke [mm] = −u_z, force [N] = F_z on the tool from the fabric) of a run's tool_forces."""
    tf = (results.get("tool_forces") or {}).get(tool)
    if not tf:
        raise ResultError(f"results.json has no tool_forces.{tool} (a run without [tooling]?)")
    d = -np.array([v[2] for v in tf["displacement"]])
    f = np.array([v[2] for v in tf["force"]])
    return d, f

