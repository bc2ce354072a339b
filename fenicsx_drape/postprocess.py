r"""Post-processing of a finished run: shear maps, draw-in, punch force, meridians, wrinkles.

Reads a result directory as written by output.py / run.py (results.json + one XDMF/HDF5 series
per ply) with h5py only (no dolfinx, no MPI), and writes PNGs and one summary JSON:

    fenicsx-drape post results/hemisphere          # → results/hemisphere/post/
    python demos/hemisphere.py --post-only results/hemisphere

What the XDMF holds (output.py): the flat reference mesh (geometry "XY", the ply's z is not in
the file), ``displacement`` at the mesh nodes (P1: the vertex values of the P2 positions of a
degree-2 ply), cell fields (``shear_angle`` in degrees, ``contact_pressure``, …) on the cells of
that mesh. A mesh written with 6-node triangles is split into 4 linear triangles per cell
(cell values repeated). The reference height z₀ of each ply comes, in this order, from
``results["plies"][name]["z"]`` if present, else from the scene file (after [tooling] ply
placement), else 0 (then only tool distances are affected).

Definitions (all lengths mm, angles degrees)
--------------------------------------------
* Current position x = X + u, X = (X, Y, z₀). "Projected" = (x, y).
* **Draw-in** at a point P of the reference outline (corners and edge mid-points of the ply
  rectangle): with e_r = (P − c)/|P − c| the in-plane radial unit vector from the tool axis c,
  draw-in d = −u(P)·e_r (positive: the edge moved inwards). u(P) is interpolated linearly along
  the boundary polyline. A uniform in-plane shrink x = c + s(X − c) gives d = (1 − s)|P − c|.
* **Meridian** at angle φ: the ray c + r(cos φ, sin φ), r ≥ 0, in the current configuration
  projected on the xy plane; at each sample the (projected, deformed) triangle containing it
  gives the cell value (shear angle, DG0) and the barycentric interpolation of z; the arc length
  is s = Σ|x_{i+1} − x_i| along the sampled 3-D curve.
* **Shear symmetry** (:func:`mirror_symmetry`): e_sym = |γ(p) + γ(M p)| for the mirror M about
  a yarn axis through c (0 for a forming symmetric about that axis).
* **Wrinkle indicator** (:func:`wrinkle_indicator`): the signed normal deviation of each node
  from a locally fitted smooth surface (a local quadratic regression), or from the tool where
  the ply lies on it. See that function for the formula and the length scale.
* **Flange waves** (:func:`flange_waves`): the classical wrinkle measure of a hemisphere test,
  the ply's rise w = u_z above its flat position on rings r = const (current configuration)
  under the blank holder, binned by the polar angle: amplitude ½(max − min) of the ring
  profile, mean lift and number of crests.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["ResultError", "load_result", "linear_triangles", "boundary_loop", "draw_in",
           "sample_ray", "cell_to_nodes", "mirror_symmetry", "wrinkle_indicator", "flange_waves", "nodal_areas", "plot_shear_maps", "plot_draw_in",
           "plot_punch_force", "plot_meridians", "plot_wrinkles", "postprocess",
           "write_json_atomic", "WRINKLE_FIELD"]

#: name of the per-node wrinkle field (|deviation|, mm) in the files written here
WRINKLE_FIELD = "wrinkle_amplitude"
#: fit radius of the wrinkle indicator in mesh sizes (median nearest-node distance)
FIT_RADIUS_MESH_SIZES = 4.0
MERIDIAN_ANGLES = (0.0, 45.0)


class ResultError(ValueError):
    """A result directory that cannot be post-processed (missing or partial)."""


# ============================================================================== reading

def _parse_xdmf(path: Path) -> dict:
    """Mesh and per-time datasets of one XDMF file (only what output.py writes)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ResultError(f"{path}: unreadable XDMF ({exc})") from None
    dom = root.find("Domain")
    grids = dom.findall("Grid") if dom is not None else []
    mesh = next((g for g in grids if g.get("GridType") == "Uniform"), None)
    if mesh is None:
        raise ResultError(f"{path}: no mesh grid")

    def item(el, what):
        di = el.find("DataItem") if el is not None else None
        if di is None or not (di.text or "").strip():
            raise ResultError(f"{path}: no {what} data")
        h5, _, dset = di.text.strip().partition(":")
        return path.parent / h5, dset

    topo = mesh.find("Topology")
    out = {"topology": item(topo, "topology"), "geometry": item(mesh.find("Geometry"), "geometry"),
           "nodes_per_cell": int(topo.get("NodesPerElement", 3)), "fields": {}}
    for g in grids:
        if g.get("GridType") != "Collection":
            continue
        for step in g.findall("Grid"):
            t = step.find("Time")
            for att in step.findall("Attribute"):
                out["fields"].setdefault(att.get("Name"), []).append(
                    (float(t.get("Value")) if t is not None else 0.0, att.get("Center"),
                     item(att, att.get("Name"))))
    return out


def _read(ref):
    import h5py
    h5, dset = ref
    if not h5.is_file():
        raise ResultError(f"HDF5 file {h5} is missing (partial result?)")
    try:
        with h5py.File(h5, "r") as f:
            return np.asarray(f[dset][...])
    except (KeyError, OSError) as exc:
        raise ResultError(f"{h5}: cannot read {dset} ({exc})") from None


def _find_scene(result_dir: Path, results: dict):
    """The scene of the run, from results["scene_file"] (relative to cwd, to the directory that
    holds results/, or to this checkout); None if not found or not loadable."""
    name = results.get("scene_file")
    if not name:
        return None, None
    cands = [Path(name), result_dir.parent.parent / name, Path(__file__).resolve().parents[1] / name]
    for c in cands:
        if c.is_file():
            try:
                from fenicsx_drape.scene import load_scene
                return load_scene(c), str(c)
            except Exception:       # a scene that no longer validates: post-process without it
                return None, str(c)
    return None, None


def _tooling(results, scene):
    """HemisphereTooling of the run (results["tooling"] kwargs if present, else the scene)."""
    has = isinstance(results.get("tooling"), dict)
    if not has and (scene is None or scene.tooling is None):
        return None
    from fenicsx_drape.tools import HemisphereTooling
    if has:
        return HemisphereTooling(**results["tooling"])
    t = scene.tooling
    h = scene.materials[scene.plies[0].material].thickness
    return HemisphereTooling(stroke=t.punch_stroke, n_plies=len(scene.plies), ply_thickness=h,
                             holder_gap=t.holder.gap, **t.dimensions)


def load_result(result_dir, frame: int = -1) -> dict:
    """Read results.json and, per ply, the reference mesh and the fields of one frame.

    Returns ``{"dir", "results", "scene_file", "tooling", "plies": [{"name", "X" (n, 3),
    "cells" (m, 3|6), "time", "u" (n, 3), "x" (n, 3), "cell": {field: (m,)},
    "node": {field: (n, k)}, "thickness"}]}``. Raises :class:`ResultError` naming what is missing.
    """
    d = Path(result_dir)
    if not d.is_dir():
        raise ResultError(f"result directory {d} does not exist")
    rj = d / "results.json"
    if not rj.is_file():
        partial = sorted(p.name for p in d.glob(".partial-*"))
        raise ResultError(f"{d}: no results.json (the run has not finished"
                          + (f"; staging directories {partial} left" if partial else "") + ")")
    try:
        results = json.loads(rj.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ResultError(f"{rj}: malformed JSON ({exc})") from None
    outputs = results.get("outputs") or []
    if not outputs:
        raise ResultError(f"{d}: results.json lists no XDMF outputs (run with output.frames > 0)")
    scene, scene_file = _find_scene(d, results)
    tooling = _tooling(results, scene)
    zs = {p.name: p.z for p in scene.plies} if scene is not None else {}
    warp = {p.name: p.warp_angle for p in scene.plies} if scene is not None else {}
    thick = ({p.name: scene.materials[p.material].thickness for p in scene.plies}
             if scene is not None else {})
    plies = []
    for fname in outputs:
        path = d / fname
        if not path.is_file():
            raise ResultError(f"{d}: {fname} listed in results.json is missing (partial result?)")
        name = Path(fname).stem
        x = _parse_xdmf(path)
        if "displacement" not in x["fields"]:
            raise ResultError(f"{path}: no displacement field (add it to output.fields)")
        X2 = _read(x["geometry"])
        cells = _read(x["topology"]).astype(np.int64)
        X = np.zeros((X2.shape[0], 3))
        X[:, :X2.shape[1]] = X2
        X[:, 2] += _z0(name, results, zs)
        steps = x["fields"]["displacement"]
        t, _, ref = steps[frame]
        ply = {"name": name, "X": X, "cells": cells, "time": t, "node": {}, "cell": {},
               "thickness": thick.get(name, (results.get("plies", {}).get(name) or {}).get("thickness")),
               "times": [s[0] for s in steps], "warp_angle": warp.get(name)}
        for field, series in x["fields"].items():
            match = [s for s in series if abs(s[0] - t) <= 1e-12 * max(1.0, abs(t))] or [series[frame]]
            arr = _read(match[0][2])
            target = ply["cell"] if match[0][1] == "Cell" else ply["node"]
            target[field] = arr[:, 0] if arr.ndim == 2 and arr.shape[1] == 1 else arr
        u = ply["node"]["displacement"]
        ply["u"] = np.zeros((X.shape[0], 3))
        ply["u"][:, :u.shape[1]] = u
        ply["x"] = ply["node"]["position"] if "position" in ply["node"] else X + ply["u"]
        plies.append(ply)
    return {"dir": d, "results": results, "scene_file": scene_file, "tooling": tooling,
            "plies": plies}


def _z0(name, results, zs) -> float:
    p = (results.get("plies") or {}).get(name) or {}
    if "z" in p:
        return float(p["z"])
    return float(zs.get(name, 0.0))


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
    g_holder − (N − k − ½)h) = 0, g the tool's signed distance (tools.py), N plies of thickness h.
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


# ============================================================================== plots

def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _target(path) -> Path:
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"output directory {path.parent} does not exist")
    return path


def _tool_circles(ax, tooling):
    """Punch radius (dotted), die opening (solid) and outer fillet edge (dashed), about x = y = 0."""
    if tooling is None:
        return
    th = np.linspace(0, 2 * np.pi, 181)
    for r, style, label in ((tooling.punch_radius, "k:", "punch"),
                            (tooling.opening_radius, "k-", "die opening"),
                            (tooling.opening_radius + tooling.die_fillet_radius, "k--", "fillet edge")):
        ax.plot(r * np.cos(th), r * np.sin(th), style, lw=0.8, label=label)


def plot_shear_maps(plies, path, tooling=None, field="shear_angle", title=None):
    """Shear angle (degrees, common symmetric colour scale) of every ply on its deformed shape
    projected on the xy plane, seen from the top (row 1) and from the bottom (row 2: x mirrored,
    as seen looking up), with the punch, die-opening and fillet-edge circles."""
    plt = _plt()
    path = _target(path)
    from matplotlib.tri import Triangulation
    vmax = max(float(np.nanmax(np.abs(p["cell"][field]))) for p in plies)
    vmax = max(5.0, 5.0 * math.ceil(vmax / 5.0))
    fig, axes = plt.subplots(2, len(plies), figsize=(max(6.0, 3.0 * len(plies) + 1.2), 6.4), squeeze=False,
                             constrained_layout=True)
    for j, p in enumerate(plies):
        tri, parent = linear_triangles(p["cells"])
        for row, mirror in ((0, False), (1, True)):
            ax = axes[row, j]
            im = ax.tripcolor(Triangulation(p["x"][:, 0], p["x"][:, 1], tri),
                              facecolors=p["cell"][field][parent], cmap="RdBu_r", vmin=-vmax, vmax=vmax)
            _tool_circles(ax, tooling)
            ax.set_aspect("equal")
            if mirror:
                ax.invert_xaxis()                 # seen from below: x runs right to left
            ax.set_title(f"{p['name']} — {'top' if row == 0 else 'bottom'} view", fontsize=9)
            ax.set_xlabel("x [mm]" + (" (from below)" if mirror else ""), fontsize=8)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel("y [mm]", fontsize=8)
                if tooling is not None and row == 0:
                    ax.legend(fontsize=6, loc="lower left", framealpha=0.7)
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="shear angle γ [°]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_draw_in(plies, drawins, path, tooling=None):
    """Reference (grey) and final (colour) outline of every ply, projected, with the draw-in at
    the corners and edge mid-points written next to them."""
    plt = _plt()
    path = _target(path)
    fig, axes = plt.subplots(1, len(plies), figsize=(3.6 * len(plies), 3.9), squeeze=False)
    for ax, p, d in zip(axes[0], plies, drawins):
        ax.plot(*d["outline_reference"].T, color="0.6", lw=1, label="reference")
        ax.plot(*d["outline_final"].T, "C0-", lw=1.2, label="final")
        for v in d["points"].values():
            fx, fy = v["final"]
            ax.plot(fx, fy, "C3.", ms=4)
            ax.annotate(f"{v['draw_in']:.1f}", (fx, fy), fontsize=6, ha="center",
                        xytext=(0, 4), textcoords="offset points")
        _tool_circles(ax, tooling)
        ax.set_aspect("equal")
        ax.set_title(f"{p['name']}: draw-in [mm]", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def punch_curve(results, tool="punch"):
    """(stroke [mm] = −u_z, force [N] = F_z on the tool from the fabric) of a run's tool_forces."""
    tf = (results.get("tool_forces") or {}).get(tool)
    if not tf:
        raise ResultError(f"results.json has no tool_forces.{tool} (a run without [tooling]?)")
    d = -np.array([v[2] for v in tf["displacement"]])
    f = np.array([v[2] for v in tf["force"]])
    return d, f


def plot_punch_force(results, path):
    """Punch force (z reaction of the fabric on the punch) against the punch stroke."""
    plt = _plt()
    path = _target(path)
    d, f = punch_curve(results)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(d, f, "C0-", lw=1.5, label="punch")
    try:
        dh, fh = punch_curve(results, "holder")
        ax.plot(d, fh, "C2--", lw=1, label="blank holder (reaction)")
    except ResultError:
        pass
    k = int(np.argmax(f))
    ax.plot(d[k], f[k], "C3o", ms=4)
    ax.annotate(f"max {f[k]:.0f} N at {d[k]:.1f} mm", (d[k], f[k]), fontsize=8,
                xytext=(-150, -4), textcoords="offset points")
    ax.set_xlabel("punch stroke [mm]")
    ax.set_ylabel("force [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{results.get('scene', '')}: punch force–displacement", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_meridians(meridians, path, tooling=None):
    """Shear angle along the 0° and 45° meridians of every ply against the arc length."""
    plt = _plt()
    path = _target(path)
    fig, axes = plt.subplots(1, len(MERIDIAN_ANGLES), figsize=(5.2 * len(MERIDIAN_ANGLES), 4), squeeze=False)
    for ax, ang in zip(axes[0], MERIDIAN_ANGLES):
        for j, (name, m) in enumerate(meridians.items()):
            s = m[f"{ang:g}"]
            ax.plot(s["s"], s["value"], f"C{j}-", lw=1.2, label=name)
        if tooling is not None:
            ax.axvline(0.5 * np.pi * tooling.punch_radius, color="k", ls=":", lw=0.8,
                       label="punch equator (πR/2)")
        ax.set_xlabel("arc length from the pole [mm]")
        ax.set_ylabel("shear angle γ [°]")
        ax.set_title(f"{ang:g}° meridian", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_wrinkles(plies, wrinkles, path, tooling=None):
    """Wrinkle amplitude |δ| per node (mm) on the projected deformed plies, common scale."""
    plt = _plt()
    path = _target(path)
    from matplotlib.tri import Triangulation
    vmax = max(max(w["max_amplitude"] for w in wrinkles), 1e-6)
    fig, axes = plt.subplots(1, len(plies), figsize=(3.0 * len(plies) + 1.2, 3.4), squeeze=False,
                             constrained_layout=True)
    for ax, p, w in zip(axes[0], plies, wrinkles):
        tri, _ = linear_triangles(p["cells"])
        im = ax.tripcolor(Triangulation(p["x"][:, 0], p["x"][:, 1], tri), w["amplitude"],
                          shading="gouraud", cmap="viridis", vmin=0, vmax=vmax)
        ax.plot(*np.asarray(w["max_position"])[:2], "r+", ms=8)
        _tool_circles(ax, tooling)
        ax.set_aspect("equal")
        ax.set_title(f"{p['name']}: max {w['max_amplitude']:.2f} mm", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label=f"{WRINKLE_FIELD} [mm]")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ============================================================================== driver

def write_json_atomic(path, data) -> None:
    """JSON via a temporary file in the same directory and os.replace (never half-written).
    (output.write_json_atomic does the same but output.py imports dolfinx, which this module
    must not need.)"""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1, default=_jsonable)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _polar(p, c=(0.0, 0.0)):
    dx, dy = p[0] - c[0], p[1] - c[1]
    return {"r": float(math.hypot(dx, dy)), "theta_deg": float(math.degrees(math.atan2(dy, dx)))}


def postprocess(result_dir, out_dir=None, wrinkle_radius=None, wrinkle_threshold=0.5,
                use_tools=True, log=print) -> dict:
    """Everything above for one result directory; PNGs, per-ply VTU (final shape with
    shear_angle and wrinkle_amplitude) and ``postprocess.json`` into ``out_dir``
    (default RESULT_DIR/post). Returns the summary."""
    res = load_result(result_dir)
    out = Path(out_dir) if out_dir is not None else Path(result_dir) / "post"
    out.mkdir(parents=True, exist_ok=True)
    plies, tooling, results = res["plies"], res["tooling"], res["results"]
    tool_pos = {k: v["displacement"][-1] for k, v in (results.get("tool_forces") or {}).items()}
    summary = {"result_dir": str(res["dir"]), "scene": results.get("scene"),
               "scene_file_used": res["scene_file"], "time": plies[0]["time"],
               "definitions": {
                   "shear_angle_deg": "cell value of the last frame (output.py, DG0)",
                   "draw_in_mm": "-u·e_r at the reference corner/mid-edge point, e_r radial from the tool axis; > 0 inwards",
                   "meridian": "ray from the pole in the projected current configuration; s = arc length along the surface",
                   "wrinkle_amplitude_mm": "|normal deviation| from a local quadratic least-squares fit over radius rho "
                                           "(or from the tool/stack surface where |d| <= band); see postprocess.wrinkle_indicator",
                   "flange_waves": "rise u_z of the ply above the flat blank on rings r = holder inner radius + 5/15/25 mm "
                                   "(current configuration), binned by polar angle: amplitude (max-min)/2, mean lift, "
                                   "crests; see postprocess.flange_waves"},
               "plies": {}, "meridians": {}}
    drawins, wrinkles, meridians = [], [], {}
    n_plies = len(plies)
    for k, p in enumerate(plies):
        # radial directions and meridians from the tool axis (x = y = 0) when there are tools,
        # else from the centre of the ply's reference box
        center = ((0.0, 0.0) if tooling is not None else
                  tuple(0.5 * (p["X"][:, :2].min(axis=0) + p["X"][:, :2].max(axis=0))))
        gam = p["cell"].get("shear_angle")
        info = {}
        if gam is not None:
            tri, parent = linear_triangles(p["cells"])
            cen = p["x"][tri].mean(axis=1)
            j = int(np.argmax(np.abs(gam[parent])))
            info["shear_angle_deg"] = {"max_abs": float(np.abs(gam).max()), "max": float(gam.max()),
                                       "min": float(gam.min()), "p99_abs": float(np.percentile(np.abs(gam), 99)),
                                       "max_abs_at": {"position": cen[j].tolist(), **_polar(cen[j], center)}}
            meridians[p["name"]] = {f"{a:g}": sample_ray(p["x"], p["cells"], gam, a, center)
                                    for a in MERIDIAN_ANGLES}
            if p.get("warp_angle") is not None:
                r_sym = tooling.opening_radius if tooling is not None else None
                info["shear_symmetry_deg"] = {
                    name: mirror_symmetry(p["x"], p["cells"], gam, p["warp_angle"] + off, center, r_sym)
                    for name, off in (("warp_axis", 0.0), ("weft_axis", 90.0))}
        d = draw_in(p["X"], p["u"], p["cells"], center)
        drawins.append(d)
        info["draw_in_mm"] = {name: {"draw_in": v["draw_in"], "tangential": v["tangential"],
                                     "reference": v["reference"], "final": v["final"]}
                              for name, v in d["points"].items()}
        info["draw_in_mm"]["max"] = d["max_draw_in"]
        info["draw_in_mm"]["min"] = d["min_draw_in"]
        dist = None
        if use_tools and tooling is not None and p["thickness"]:
            dist = hemisphere_tool_distance(tooling, tool_pos, k, n_plies, p["thickness"])
        w = wrinkle_indicator(p["x"], p["cells"], radius=wrinkle_radius, tool_distance=dist,
                              threshold=wrinkle_threshold)
        wrinkles.append(w)
        info["wrinkle"] = {"max_amplitude_mm": w["max_amplitude"],
                           "max_deviation_signed_mm": float(w["deviation"][w["max_node"]]),
                           "at": {"position": w["max_position"], **_polar(w["max_position"], center),
                                  "reference": p["X"][w["max_node"]].tolist()},
                           "threshold_mm": w["threshold"], "area_above_threshold_mm2": w["area_above_threshold"],
                           "fit_radius_mm": w["radius"], "mesh_size_mm": w["mesh_size"],
                           "nodes_on_tool": int(w["on_tool"].sum()), "tool_reference": dist is not None,
                           "band_mm": w["band"]}
        if tooling is not None:
            # rings under the blank holder, 5 / 15 / 25 mm outside its inner edge
            r0 = float(tooling.holder_inner)
            info["flange_waves"] = flange_waves(p["x"], p["u"][:, 2], [r0 + 5.0, r0 + 15.0, r0 + 25.0],
                                                center)
        summary["plies"][p["name"]] = info
        _write_vtu(out / f"{p['name']}_final.vtu", p, w)
    summary["meridians"] = {name: {a: {key: np.asarray(v).tolist() for key, v in s.items()}
                                   for a, s in m.items()} for name, m in meridians.items()}
    files = []
    if meridians:
        names = " / ".join(p["name"] for p in plies)
        files.append(plot_shear_maps(plies, out / "shear_maps.png", tooling,
                                     title=f"{results.get('scene', '')}: shear angle of {names} at "
                                           f"t = {plies[0]['time']:.4g} s (final frame)"))
        files.append(plot_meridians(meridians, out / "meridians.png", tooling))
    files.append(plot_draw_in(plies, drawins, out / "draw_in.png", tooling))
    files.append(plot_wrinkles(plies, wrinkles, out / "wrinkles.png", tooling))
    if (results.get("tool_forces") or {}).get("punch"):
        files.append(plot_punch_force(results, out / "punch_force.png"))
        s, f = punch_curve(results)
        summary["punch"] = {"max_force_N": float(f.max()), "at_stroke_mm": float(s[int(np.argmax(f))]),
                            "final_force_N": float(f[-1]), "final_stroke_mm": float(s[-1])}
    e = results.get("energies") or {}
    if e:
        summary["energies"] = {k: e.get(k) for k in ("external", "internal", "kinetic", "friction",
                                                     "damping", "balance_error")}
    summary["checks"] = run_checks(results, plies[0]["thickness"])
    summary["files"] = [f.name for f in files] + [f"{p['name']}_final.vtu" for p in plies]
    write_json_atomic(out / "postprocess.json", summary)
    log(f"post-processing of {res['dir']} written to {out}: " + ", ".join(summary["files"]))
    return summary


def run_checks(results, thickness=None) -> dict:
    """The run-quality targets of the hemisphere issue, from results.json: |energy balance
    error| ≤ 1 %, max kinetic/internal energy ratio ≤ 5 % (second half of the run, as the solver
    reports it), max penetration ≤ 5 % of the ply thickness. Each: {"value", "limit", "ok"}."""
    out = {}
    e = (results.get("energies") or {}).get("balance_error")
    if e is not None:
        out["energy_balance_error"] = {"value": e, "limit": 0.01, "ok": abs(e) <= 0.01}
    c = results.get("contact") or {}
    if c.get("kinetic_internal_ratio_max") is not None:
        v = c["kinetic_internal_ratio_max"]
        out["kinetic_over_internal_max"] = {"value": v, "limit": 0.05, "ok": v <= 0.05}
    h = results.get("history") or {}
    if h.get("energies") and h.get("time"):
        t = np.asarray(h["time"], dtype=float)
        K = np.array([e.get("kinetic", 0.0) for e in h["energies"]])
        U = np.array([e.get("internal", 0.0) for e in h["energies"]])
        q = np.where(U > 0, K / np.where(U > 0, U, 1.0), np.inf)
        late = t >= 0.5 * t[-1]
        i = int(np.flatnonzero(late)[np.argmax(q[late])])
        out["kinetic_over_internal_history"] = {"value": float(q[i]), "at_time": float(t[i]),
                                                "final": float(q[-1]), "limit": 0.05,
                                                "ok": bool(q[i] <= 0.05),
                                                "note": "max over the history frames of the second half"}
    if c.get("max_penetration") is not None and thickness:
        v = c["max_penetration"] / thickness
        out["penetration_over_thickness"] = {"value": v, "limit": 0.05, "ok": v <= 0.05,
                                             "tool": c.get("max_penetration_tool", 0.0) / thickness,
                                             "ply": c.get("max_penetration_ply", 0.0) / thickness}
    return out


def _write_vtu(path, ply, w):
    """Final deformed ply (linear triangles) with shear_angle (cell) and wrinkle_amplitude,
    wrinkle_deviation (point) for ParaView; skipped silently without meshio."""
    try:
        import meshio
    except ImportError:        # pragma: no cover
        return
    tri, parent = linear_triangles(ply["cells"])
    cell_data = {k: [np.asarray(v)[parent]] for k, v in ply["cell"].items() if np.ndim(v) == 1}
    meshio.write(str(path), meshio.Mesh(ply["x"], [("triangle", tri)],
                                        point_data={WRINKLE_FIELD: w["amplitude"],
                                                    "wrinkle_deviation": w["deviation"],
                                                    "displacement": ply["u"]},
                                        cell_data=cell_data))
