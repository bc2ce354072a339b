r"""Per-element yarn directions, shear angle and thickness of each ply at one frame of a result.

The result directory holds, per ply, the flat reference mesh X (in the ply's plane z = z₀) and
the current node positions x (fenicsx_drape.post.reading.load_result).

**Degree 1** (3-node triangles): on every triangle the deformation gradient is constant,

    F = [x₂ − x₁, x₃ − x₁] [X₂ − X₁, X₃ − X₁]⁻¹        (3×2, reference in-plane coordinates),

and the current yarn directions are the images of the reference ones (docs/method.md §2),

    f₁ = F a₁ / |F a₁|,  f₂ = F a₂ / |F a₂|,   a₁ = (cos θ₀, sin θ₀),  a₂ = (−sin θ₀, cos θ₀),

θ₀ the ply's warp angle in the scene. They lie in the plane of the deformed triangle. The shear
angle is γ = asin(f₁·f₂) (positive when the yarns close up, as in the solver), and the
thickness follows from the volume of the element, t = t₀ A₀/A (A₀, A the reference and current
areas; for inextensible yarns A/A₀ = cos γ, so t = t₀/cos γ). The *thinning factor* is t/t₀.

**Degree 2** (6-node triangles: the vertices, then the mid-side nodes of edges (1, 2), (0, 2),
(0, 1), the formed positions of all six known): each cell is exported as its 4 linear
sub-triangles (0, 5, 4), (5, 1, 3), (4, 3, 2), (3, 4, 5) through its nodes. On the cell the
position is quadratic, x(ξ) = Σ_k x_k N_k(ξ) with the P2 shape functions N_k (barycentric λ₀ =
1 − ξ − η, λ₁ = ξ, λ₂ = η: N_i = λ_i(2λ_i − 1) at the vertices, N₃ = 4λ₁λ₂, N₄ = 4λ₀λ₂,
N₅ = 4λ₀λ₁), and every sub-triangle s gets the deformation at its centroid ξ_s ((1/6, 1/6),
(2/3, 1/6), (1/6, 2/3), (1/3, 1/3) on the reference cell):

    F_s = (Σ_k x_k ∇_ξN_k(ξ_s)) (Σ_k X_k ∇_ξN_k(ξ_s))⁻¹,

the yarn directions F_s a_α/|F_s a_α| projected onto the sub-triangle's plane (normal n) and
normalised, f_α = (d − (d·n) n)/|…|, the shear angle γ = asin(f₁·f₂) of these, and the thickness
from the local area change J = √det(F_sᵀF_s) at the centroid, t = t₀/J.

Element frame (used by every writer that measures angles from the first element edge): with the
nodes x₁, x₂, x₃ in the order written,

    e₁ = (x₂ − x₁)/|x₂ − x₁|,   n = (x₂ − x₁) × (x₃ − x₁) / |…|,   e₂ = n × e₁,

and the angle of a direction d is ψ = atan2(d·e₂, d·e₁) (counter-clockwise about n). A yarn is
a line, so angles are reduced modulo 180° to [−90°, 90°). The node order of every triangle is
that of a counter-clockwise reference triangle, so n is the image of the reference +z.

A degree-2 ply's result mesh has 3-node cells; its 6-node cells are rebuilt from the cell
fields of the mid-side positions (:data:`MIDSIDE_FIELD`, :func:`p2_cells`). A result without
them (its files hold the P2 positions at the vertices only) is exported on the triangles of its
vertices, as degree 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fenicsx_drape.post.metrics import linear_triangles
from fenicsx_drape.post.reading import ResultError, load_result

__all__ = ["PlyOrientation", "DrapeOrientations", "ply_orientation", "load_orientations",
           "element_frame", "angle_in_frame", "line_angle", "deformation_gradients_P1",
           "deformation_gradients_P2", "p2_shape_gradients", "p2_cells", "midside_positions",
           "numbering",
           "keyword_name", "edge_angles", "MIDSIDE_FIELD", "P2_SUBTRIANGLE_CENTROIDS"]

#: cell field of a degree-2 result (9 values per cell, mm): the current positions of the cell's
#: mid-side nodes on its edges (1, 2), (0, 2), (0, 1), value 3k + j the coordinate j of edge k's
#: node, from which :func:`p2_cells` rebuilds the 6-node cells of a result whose mesh has 3-node
#: cells; one (m, 9) field of that name (what output.frames writes), or the nine scalar cell
#: fields ``midside_position_0`` ... ``midside_position_8``
MIDSIDE_FIELD = "midside_position"

#: reference centroids ξ_s of the 4 sub-triangles of post.metrics.linear_triangles, in its order
#: (0, 5, 4), (5, 1, 3), (4, 3, 2), (3, 4, 5)
P2_SUBTRIANGLE_CENTROIDS = np.array([[1.0 / 6.0, 1.0 / 6.0], [2.0 / 3.0, 1.0 / 6.0],
                                     [1.0 / 6.0, 2.0 / 3.0], [1.0 / 3.0, 1.0 / 3.0]])


@dataclass
class PlyOrientation:
    """One ply at one frame: a triangle mesh and per-element yarn data (see the module doc).

    points (n, 3) current node positions; triangles (m, 3) node indices (counter-clockwise in
    the reference); parent (m,) the result mesh's cell of each triangle; warp, weft, normal
    (m, 3) unit vectors; shear_angle (m,) degrees; thinning (m,) t/t₀; thickness (m,) mm;
    nominal_thickness t₀ and warp_angle θ₀ (degrees from the x axis) of the ply."""

    name: str
    points: np.ndarray
    triangles: np.ndarray
    parent: np.ndarray
    warp: np.ndarray
    weft: np.ndarray
    normal: np.ndarray
    shear_angle: np.ndarray
    thinning: np.ndarray
    thickness: np.ndarray
    nominal_thickness: float
    warp_angle: float

    @property
    def n_elements(self) -> int:
        return int(self.triangles.shape[0])


@dataclass
class DrapeOrientations:
    """All plies of a result at one frame, in stacking order (the order of results.json)."""

    scene: str
    time: float
    source: str
    plies: list


def deformation_gradients_P1(X, x, triangles):
    """F (m, 3, 2) of linear triangles: F = [x₂ − x₁, x₃ − x₁] [X₂ − X₁, X₃ − X₁]⁻¹, X in-plane."""
    X = np.asarray(X, dtype=float)[:, :2]
    x = np.asarray(x, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    dX = np.stack([X[t[:, 1]] - X[t[:, 0]], X[t[:, 2]] - X[t[:, 0]]], axis=2)   # (m, 2, 2)
    dx = np.stack([x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]]], axis=2)   # (m, 3, 2)
    return np.einsum("mij,mjk->mik", dx, np.linalg.inv(dX))


def p2_shape_gradients(xi):
    r"""∇_ξ N_k (n, 6, 2) of the P2 shape functions at reference points ``xi`` (n, 2).

    With λ₀ = 1 − ξ − η, λ₁ = ξ, λ₂ = η: N_i = λ_i(2λ_i − 1) (i = 0, 1, 2), N₃ = 4λ₁λ₂,
    N₄ = 4λ₀λ₂, N₅ = 4λ₀λ₁ (node 3 on edge (1, 2), 4 on (0, 2), 5 on (0, 1): dolfinx's order),
    and ∇λ₀ = (−1, −1), ∇λ₁ = (1, 0), ∇λ₂ = (0, 1)."""
    xi = np.atleast_2d(np.asarray(xi, dtype=float))
    l1, l2 = xi[:, 0, None], xi[:, 1, None]
    l0 = 1.0 - l1 - l2
    g0, g1, g2 = np.array([-1.0, -1.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0])
    return np.stack([(4.0 * l0 - 1.0) * g0, (4.0 * l1 - 1.0) * g1, (4.0 * l2 - 1.0) * g2,
                     4.0 * (l2 * g1 + l1 * g2), 4.0 * (l2 * g0 + l0 * g2),
                     4.0 * (l1 * g0 + l0 * g1)], axis=1)


def deformation_gradients_P2(X, x, cells, xi):
    r"""F (m, 3, 2) of 6-node cells, each at its own reference point ``xi`` (m, 2):
    F = (Σ_k x_k ∇_ξN_k) (Σ_k X_k ∇_ξN_k)⁻¹, X in-plane (:func:`p2_shape_gradients`)."""
    X = np.asarray(X, dtype=float)[:, :2]
    x = np.asarray(x, dtype=float)
    c = np.asarray(cells, dtype=np.int64)
    dN = p2_shape_gradients(xi)                                 # (m, 6, 2)
    dXdxi = np.einsum("mki,mkj->mij", X[c], dN)                 # (m, 2, 2)
    dxdxi = np.einsum("mki,mkj->mij", x[c], dN)                 # (m, 3, 2)
    return np.einsum("mij,mjk->mik", dxdxi, np.linalg.inv(dXdxi))


def p2_cells(X, x, cells, midside):
    """6-node cells of a mesh of 3-node cells and the current positions of every cell's mid-side
    nodes (``midside`` (m, 9): edges (1, 2), (0, 2), (0, 1), :data:`MIDSIDE_FIELD`).

    One node per edge, shared by the cells of that edge, numbered after the vertices (in the
    order of the sorted edges); its reference position is the edge's mid-point (the flat mesh has
    straight edges) and its current position the value of the edge's first cell. Returns
    (X (n + e, 3), x (n + e, 3), cells (m, 6))."""
    X = np.asarray(X, dtype=float)
    x = np.asarray(x, dtype=float)
    c = np.asarray(cells, dtype=np.int64)
    m = c.shape[0]
    mid = np.asarray(midside, dtype=float).reshape(m * 3, 3)
    edges = np.sort(c[:, [1, 2, 0, 2, 0, 1]].reshape(m * 3, 2), axis=1)
    uniq, first, inverse = np.unique(edges, axis=0, return_index=True, return_inverse=True)
    n = X.shape[0]
    X6 = np.concatenate([X, 0.5 * (X[uniq[:, 0]] + X[uniq[:, 1]])])
    x6 = np.concatenate([x, mid[first]])
    return X6, x6, np.concatenate([c, n + inverse.reshape(m, 3)], axis=1)


def midside_positions(cell_fields):
    """The (m, 9) mid-side positions of a result's cell fields (:data:`MIDSIDE_FIELD`, as one
    field or as nine scalar ones), or None when the result has none."""
    cell_fields = cell_fields or {}
    if MIDSIDE_FIELD in cell_fields:
        return np.asarray(cell_fields[MIDSIDE_FIELD], dtype=float).reshape(-1, 9)
    names = [f"{MIDSIDE_FIELD}_{k}" for k in range(9)]
    if all(n in cell_fields for n in names):
        return np.stack([np.asarray(cell_fields[n], dtype=float).reshape(-1) for n in names], axis=1)
    return None


def element_frame(points, triangles):
    """e₁ along the first edge, n the unit normal (x₂ − x₁) × (x₃ − x₁), e₂ = n × e₁; (m, 3) each."""
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    e1 = _unit(b - a)
    n = _unit(np.cross(b - a, c - a))
    return e1, np.cross(n, e1), n


def line_angle(psi_deg):
    """An angle of a line reduced modulo 180° to [−90°, 90°)."""
    return np.mod(np.asarray(psi_deg, dtype=float) + 90.0, 180.0) - 90.0


def angle_in_frame(d, e1, e2):
    """Angle (degrees, [−90°, 90°)) of the directions d (m, 3) from e₁ towards e₂."""
    d = np.asarray(d, dtype=float)
    return line_angle(np.degrees(np.arctan2(np.einsum("ij,ij->i", d, e2),
                                            np.einsum("ij,ij->i", d, e1))))


def edge_angles(ply):
    """ψ(f₁), ψ(f₂) (degrees, [−90°, 90°)): the warp and weft angles of every element from its
    first edge, counter-clockwise about its normal (the element frame above)."""
    e1, e2, _ = element_frame(ply.points, ply.triangles)
    return angle_in_frame(ply.warp, e1, e2), angle_in_frame(ply.weft, e1, e2)


def _unit(v):
    return v / np.linalg.norm(v, axis=1)[:, None]


def ply_orientation(ply: dict, warp_angle=None, thickness=None) -> PlyOrientation:
    """Yarn directions, shear angle and thickness of one ply of :func:`load_result`.

    ``warp_angle`` (degrees) and ``thickness`` (mm) override the scene's values (needed when
    the scene file of the result cannot be found)."""
    name = ply["name"]
    theta = warp_angle if warp_angle is not None else ply.get("warp_angle")
    t0 = thickness if thickness is not None else ply.get("thickness")
    if theta is None or t0 is None:
        raise ResultError(f"ply {name}: the warp angle and thickness come from the scene file, "
                          "which was not found; give them (warp_angle=, thickness=)")
    X = np.asarray(ply["X"], dtype=float)
    x = np.asarray(ply["x"], dtype=float)
    cells = np.asarray(ply["cells"], dtype=np.int64)
    midside = midside_positions(ply.get("cell"))
    if cells.shape[1] == 3 and midside is not None:
        X, x, cells = p2_cells(X, x, cells, midside)
    if cells.shape[1] == 6:
        return _p2_orientation(name, X, x, cells, float(theta), float(t0))
    tri, parent = linear_triangles(ply["cells"])
    tri = tri.copy()
    d1, d2 = X[tri[:, 1], :2] - X[tri[:, 0], :2], X[tri[:, 2], :2] - X[tri[:, 0], :2]
    area0 = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    flip = area0 < 0.0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    area0 = np.abs(area0)
    th = math.radians(float(theta))
    a1 = np.array([math.cos(th), math.sin(th)])
    a2 = np.array([-math.sin(th), math.cos(th)])
    F = deformation_gradients_P1(X, x, tri)
    warp, weft = _unit(F @ a1), _unit(F @ a2)
    _, _, normal = element_frame(x, tri)
    area = 0.5 * np.linalg.norm(np.cross(x[tri[:, 1]] - x[tri[:, 0]], x[tri[:, 2]] - x[tri[:, 0]]), axis=1)
    thinning = area0 / area
    gamma = np.degrees(np.arcsin(np.clip(np.einsum("ij,ij->i", warp, weft), -1.0, 1.0)))
    return PlyOrientation(name=name, points=x.copy(), triangles=tri, parent=parent, warp=warp,
                          weft=weft, normal=normal, shear_angle=gamma, thinning=thinning,
                          thickness=float(t0) * thinning, nominal_thickness=float(t0),
                          warp_angle=float(theta))


def _p2_orientation(name, X, x, cells, theta, t0) -> PlyOrientation:
    """A degree-2 ply on the 4 sub-triangles of each 6-node cell (module doc, degree 2)."""
    tri, parent = linear_triangles(cells)
    tri = tri.copy()
    d1, d2 = X[tri[:, 1], :2] - X[tri[:, 0], :2], X[tri[:, 2], :2] - X[tri[:, 0], :2]
    flip = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] < 0.0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    xi = np.tile(P2_SUBTRIANGLE_CENTROIDS, (cells.shape[0], 1))
    F = deformation_gradients_P2(X, x, cells[parent], xi)
    th = math.radians(theta)
    a1 = np.array([math.cos(th), math.sin(th)])
    a2 = np.array([-math.sin(th), math.cos(th)])
    _, _, normal = element_frame(x, tri)
    warp, weft = _in_plane(F @ a1, normal), _in_plane(F @ a2, normal)
    thinning = 1.0 / np.sqrt(np.linalg.det(np.einsum("mki,mkj->mij", F, F)))
    gamma = np.degrees(np.arcsin(np.clip(np.einsum("ij,ij->i", warp, weft), -1.0, 1.0)))
    return PlyOrientation(name=name, points=x.copy(), triangles=tri, parent=parent, warp=warp,
                          weft=weft, normal=normal, shear_angle=gamma, thinning=thinning,
                          thickness=t0 * thinning, nominal_thickness=t0, warp_angle=theta)


def _in_plane(d, n):
    """d − (d·n) n, normalised: d projected onto the plane of normal n."""
    return _unit(d - np.einsum("ij,ij->i", d, n)[:, None] * n)


def load_orientations(result_dir, frame: int = -1, warp_angles=None, thickness=None) -> DrapeOrientations:
    """Every ply of a result directory at one frame (default: the last).

    ``warp_angles``/``thickness``: optional {ply name: value} overrides of the scene's values."""
    res = load_result(result_dir, frame=frame)
    warp_angles, thickness = warp_angles or {}, thickness or {}
    plies = [ply_orientation(p, warp_angles.get(p["name"]), thickness.get(p["name"]))
             for p in res["plies"]]
    scene = res["results"].get("scene") or Path(result_dir).name
    return DrapeOrientations(scene=str(scene), time=float(res["plies"][0]["time"]),
                             source=str(Path(result_dir)), plies=plies)


def numbering(plies):
    """Solver ids (from 1) of every ply's nodes and elements, numbered ply after ply:
    [(node_ids (n,), element_ids (m,))] in the order of ``plies``."""
    out, n0, e0 = [], 0, 0
    for p in plies:
        n, m = p.points.shape[0], p.n_elements
        out.append((np.arange(n0 + 1, n0 + n + 1), np.arange(e0 + 1, e0 + m + 1)))
        n0, e0 = n0 + n, e0 + m
    return out


def keyword_name(name: str) -> str:
    """A ply name as a solver label: upper case, characters other than A-Z, 0-9, _ as _."""
    s = "".join(c if c.isalnum() or c == "_" else "_" for c in str(name).upper())
    return s if s and s[0].isalpha() else "P" + s
