r"""Draped yarn directions mapped onto the user's structural mesh of the part's mid-surface.

Every element E of the structural mesh (structural_mesh.py), with centroid c and unit normal
n_E, gets from each ply k of the stack (the order of results.json, bottom first) the data of
the draped material point nearest to where that ply sits above or below c:

1. **Offset of the ply.** Ply k's mid-surface lies at the signed distance

       o_k = Σ_{j<k} t_j + t_k/2 − T/2,   T = Σ_j t_j   (t_j the nominal thicknesses),

   from the stack's mid-surface, along the draped normal (the image of the reference +z: the
   stacking direction); for n plies of equal thickness t, o_k = (k − (n − 1)/2) t. The sign
   of n_E (the node order of the user's element) is matched to the draped normal first: s =
   sign(n_E · n_d), n_d the normal of the draped triangle nearest to c. The query point is
   q = c + o_k s n_E.
2. **Closest point.** p = argmin over the draped triangles of |q − p|: candidates are the
   triangles whose centroid lies within min(d₁, δ) + R of q (cKDTree; d₁ the distance to the
   triangle of the nearest centroid, δ the tolerance, R the largest centroid-to-vertex
   distance of the ply: no closer triangle can lie outside), then the exact point-to-triangle
   closest point (Ericson, Real-Time Collision Detection, 2005, §5.1.5) on each; ties go to the
   lowest triangle index. The element is **unmapped** when |q − p| > δ (default δ = T).
3. **Values.** The draped directions, shear and thickness are constant on each draped linear
   triangle (F is, orientations.py), so the value at p is the value of the triangle holding p,
   exactly (no interpolation; the mapped field is piecewise constant on the draped mesh, sampled
   at one point per structural element). Each yarn direction f is projected onto the plane of
   each written triangle τ of E (normal n_τ; a quadrilateral is written as two triangles) and
   normalised,

       f' = (f − (f·n_τ) n_τ) / |f − (f·n_τ) n_τ|,

   warp and weft separately (each a unit vector tangent to τ; the angle between them is kept,
   not forced to 90°), so the shear angle written is γ' = asin(f₁'·f₂') (= γ where τ is
   parallel to the draped triangle). The thickness t = t₀ A₀/A and the thinning t/t₀ are those
   of the draped triangle. An element whose plane holds a yarn direction's normal (|f − (f·n_τ)
   n_τ| < 1e-6) is unmapped as well.

The mapped plies are orientations.PlyOrientation on the structural mesh, so every export writer
writes them: one element set, part or property per ply, each on its own copy of the structural
mesh (nodes as given: the offsets o_k locate the plies' material only, they do not move the
written nodes).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fenicsx_drape.export.orientations import DrapeOrientations, PlyOrientation, element_frame
from fenicsx_drape.export.structural_mesh import StructuralMesh

__all__ = ["PlyMapping", "MappedDrape", "UnmappedElements", "UnmappedWarning", "stack_offsets",
           "closest_points_on_triangles", "closest_on_surface", "map_ply", "map_orientations",
           "PROJECTION_FLOOR"]

#: smallest |f − (f·n) n| of a yarn projected onto an element's plane
PROJECTION_FLOOR = 1e-6


class UnmappedElements(ValueError):
    """Elements of the structural mesh farther than the tolerance from a draped ply."""


class UnmappedWarning(UserWarning):
    """Unmapped elements left out of the written files (allow_unmapped=True)."""


@dataclass
class PlyMapping:
    """One ply mapped onto a structural mesh of M elements.

    offset o_k (mm); source (M,) the draped triangle holding the closest point p; closest (M, 3)
    p; distance (M,) |q − p| (mm); mapped (M,) bool; orientation: the ply's data on the
    triangles of the structural mesh (all of them; the unmapped ones carry the nearest values)."""

    name: str
    offset: float
    source: np.ndarray
    closest: np.ndarray
    distance: np.ndarray
    mapped: np.ndarray
    orientation: PlyOrientation


@dataclass
class MappedDrape:
    """Every ply of a drape on one structural mesh; element: (m,) the mesh element of each
    written triangle."""

    drape: DrapeOrientations
    mesh: StructuralMesh
    tolerance: float
    element: np.ndarray
    plies: list

    @property
    def n_unmapped(self) -> int:
        return int(sum(np.count_nonzero(~p.mapped) for p in self.plies))

    def report(self) -> str:
        """One line per ply with unmapped elements: how many, the largest distance, their ids
        and the box holding their centroids."""
        lines = []
        cent = self.mesh.centroids()
        for p in self.plies:
            bad = np.flatnonzero(~p.mapped)
            if bad.size == 0:
                continue
            ids = self.mesh.element_ids[bad]
            lo, hi = cent[bad].min(axis=0), cent[bad].max(axis=0)
            box = ", ".join(f"{a} in [{l:.4g}, {h:.4g}]" for a, l, h in zip("xyz", lo, hi))
            shown = ", ".join(str(i) for i in ids[:10]) + (", ..." if ids.size > 10 else "")
            lines.append(f"ply {p.name}: {bad.size} of {self.mesh.n_elements} elements of "
                         f"{self.mesh.name} unmapped (farther than {self.tolerance:.4g} mm from "
                         f"the draped ply at offset {p.offset:.4g} mm, largest distance "
                         f"{p.distance[bad].max():.4g} mm): elements {shown}; centroids {box}")
        return "\n".join(lines)

    def orientations(self, allow_unmapped: bool = False) -> DrapeOrientations:
        """The mapped plies for the writers (scene name ``SCENE_on_MESH``).

        Any unmapped element raises :class:`UnmappedElements` (the report as its message),
        unless ``allow_unmapped``: then they are left out of each ply's element set, with an
        :class:`UnmappedWarning`."""
        if self.n_unmapped:
            if not allow_unmapped:
                raise UnmappedElements(self.report())
            warnings.warn(self.report(), UnmappedWarning, stacklevel=2)
        plies = []
        for p in self.plies:
            keep = p.mapped[self.element]
            o = p.orientation
            plies.append(PlyOrientation(
                name=o.name, points=o.points, triangles=o.triangles[keep], parent=o.parent[keep],
                warp=o.warp[keep], weft=o.weft[keep], normal=o.normal[keep],
                shear_angle=o.shear_angle[keep], thinning=o.thinning[keep],
                thickness=o.thickness[keep], nominal_thickness=o.nominal_thickness,
                warp_angle=o.warp_angle))
        d = self.drape
        return DrapeOrientations(scene=f"{d.scene}_on_{self.mesh.name}", time=d.time,
                                 source=d.source, plies=plies)


def stack_offsets(plies) -> np.ndarray:
    """o_k = Σ_{j<k} t_j + t_k/2 − T/2 of the plies (bottom first), nominal thicknesses."""
    t = np.array([p.nominal_thickness for p in plies], dtype=float)
    return np.cumsum(t) - 0.5 * t - 0.5 * t.sum()


def _dot(u, v):
    return np.einsum("ij,ij->i", u, v)


def closest_points_on_triangles(p, a, b, c):
    """Closest point of triangle (a, b, c) to p, row by row (m, 3) each, and its distance.

    Ericson's Voronoi-region test: vertex a, b, c, edge ab, ac, bc, else the interior point
    a + v (b − a) + w (c − a) with v = v_b/(v_a + v_b + v_c), w = v_c/(…)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        denom = 1.0 / (va + vb + vc)
    conditions = [(d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3),
                  (vc <= 0) & (d1 >= 0) & (d3 <= 0), (d6 >= 0) & (d5 <= d6),
                  (vb <= 0) & (d2 >= 0) & (d6 <= 0),
                  (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)]
    choices = [a, b, a + t_ab[:, None] * ab, c, a + t_ac[:, None] * ac,
               b + t_bc[:, None] * (c - b)]
    interior = a + (vb * denom)[:, None] * ab + (vc * denom)[:, None] * ac
    q = np.select([k[:, None] for k in conditions], choices, default=interior)
    return q, np.linalg.norm(p - q, axis=1)


def closest_on_surface(points, triangles, queries, max_distance: float):
    """Closest point of a triangle surface to each query point (see the module doc, step 2).

    Returns the triangle index (k,), the closest point (k, 3) and the distance (k,); the
    result is exact wherever the distance is ≤ max_distance (beyond it the triangle of the
    nearest centroid may stand in, with its own exact distance > max_distance)."""
    pts = np.asarray(points, dtype=float)
    tri = np.asarray(triangles, dtype=np.int64)
    queries = np.asarray(queries, dtype=float)
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    centroid = (a + b + c) / 3.0
    radius = np.linalg.norm(np.stack([a, b, c]) - centroid, axis=2).max()
    tree = cKDTree(centroid)
    _, first = tree.query(queries)
    _, d1 = closest_points_on_triangles(queries, a[first], b[first], c[first])
    bound = np.minimum(d1, max_distance) + radius * (1.0 + 1e-12) + 1e-12
    near = tree.query_ball_point(queries, bound)
    counts = np.array([len(n) for n in near], dtype=np.int64)
    qi = np.concatenate([np.arange(len(queries)), np.repeat(np.arange(len(queries)), counts)])
    ti = np.concatenate([first, np.concatenate([np.asarray(n, dtype=np.int64) for n in near])
                         if counts.sum() else np.zeros(0, dtype=np.int64)])
    q, d = closest_points_on_triangles(queries[qi], a[ti], b[ti], c[ti])
    order = np.lexsort((ti, d, qi))            # per query: smallest distance, then lowest index
    best = order[np.searchsorted(qi[order], np.arange(len(queries)))]
    return ti[best], q[best], d[best]


def _project(f, n):
    """f − (f·n) n per row and its length."""
    g = f - _dot(f, n)[:, None] * n
    return g, np.linalg.norm(g, axis=1)


def map_ply(ply: PlyOrientation, mesh: StructuralMesh, offset: float, tolerance: float) -> PlyMapping:
    """One draped ply onto the structural mesh (module doc, steps 1-3)."""
    centroid, n_elem = mesh.centroids(), mesh.normals()
    tri, element = mesh.triangles()
    src0, _, _ = closest_on_surface(ply.points, ply.triangles, centroid, tolerance + abs(offset))
    side = np.where(_dot(n_elem, ply.normal[src0]) < 0.0, -1.0, 1.0)
    q = centroid + (offset * side)[:, None] * n_elem
    src, closest, distance = closest_on_surface(ply.points, ply.triangles, q, tolerance)
    mapped = distance <= tolerance
    _, _, n_tri = element_frame(mesh.points, tri)
    s = src[element]
    dirs = []
    for f in (ply.warp, ply.weft):
        g, norm = _project(f[s], n_tri)
        np.logical_and.at(mapped, element, norm >= PROJECTION_FLOOR)
        dirs.append(g / np.where(norm > 0.0, norm, 1.0)[:, None])
    warp, weft = dirs
    gamma = np.degrees(np.arcsin(np.clip(_dot(warp, weft), -1.0, 1.0)))
    orientation = PlyOrientation(
        name=ply.name, points=mesh.points, triangles=tri, parent=ply.parent[s], warp=warp,
        weft=weft, normal=n_tri, shear_angle=gamma, thinning=ply.thinning[s],
        thickness=ply.thickness[s], nominal_thickness=ply.nominal_thickness,
        warp_angle=ply.warp_angle)
    return PlyMapping(name=ply.name, offset=float(offset), source=src, closest=closest,
                      distance=distance, mapped=mapped, orientation=orientation)


def map_orientations(drape: DrapeOrientations, mesh: StructuralMesh, tolerance=None,
                     offsets=None) -> MappedDrape:
    """Every ply of ``drape`` onto ``mesh``.

    ``tolerance`` δ (mm): default T, the stack's nominal thickness; ``offsets``: o_k per ply
    (mm), default :func:`stack_offsets` (give zeros when the mesh is not the stack's
    mid-surface but, e.g., one ply's own surface)."""
    offsets = stack_offsets(drape.plies) if offsets is None else np.asarray(offsets, dtype=float)
    if offsets.shape != (len(drape.plies),):
        raise ValueError(f"{len(drape.plies)} offsets expected, got {offsets.shape}")
    if tolerance is None:
        tolerance = float(sum(p.nominal_thickness for p in drape.plies))
    if not tolerance > 0.0:
        raise ValueError(f"the mapping tolerance must be positive, got {tolerance}")
    plies = [map_ply(p, mesh, o, float(tolerance)) for p, o in zip(drape.plies, offsets)]
    _, element = mesh.triangles()
    return MappedDrape(drape=drape, mesh=mesh, tolerance=float(tolerance), element=element,
                       plies=plies)
