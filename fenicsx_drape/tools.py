r"""Rigid tools: exact primitives (punch, die, blank holder), meshed surfaces, motion.

Conventions (DESIGN §1, §7, §9; mm, N, s, t)
--------------------------------------------
* **z is up.** The stack lies flat on the die's top surface (z = ``Die.z_top``, 0 by default),
  ply k occupying z_top + offset + [k t, (k + 1) t]. The blank holder rests on the stack from
  above; the punch starts above the stack (+z), its hemispherical head pointing **down**, and
  is pushed down (−z) through the holder and die openings, drawing the stack into the die.
* Each tool is a closed **solid**. ``gap(points)`` returns for query points (n, 3)

  - ``g`` (n,): signed distance to the tool surface, **positive outside** the tool material,
    negative inside (penetration), zero on the surface;
  - ``n`` (n, 3): the unit **outward** normal at the closest point (it points out of the tool
    material, toward the fabric). Away from the surface it is (x − closest)/g, the exact
    gradient of g (continuous across the sphere/cylinder join, the fillet/plane join and
    around convex edges); on the surface it is the surface normal;
  - ``closest`` (n, 3): the closest point of the tool surface.

  g is the distance of the point itself: a ply of thickness h whose mid-surface is the query
  is in contact when g < h/2 (the contact code subtracts the offset).
* ``gap_at_nodes(x, nodes, g, n)`` is the solver's per-step form of the same query: the nodes
  ``nodes`` of a flat position vector x (3N,), read in place, g and n written into buffers the
  solver keeps with its Verlet lists (no copy, no allocation per step).
* ``bbox()`` is the axis-aligned box of the tool in its current position; ``candidates(points,
  radius)`` returns the indices of the points that may lie within ``radius`` of the tool
  surface (a superset of {i : |g_i| < radius}), so that only those are passed to ``gap``.
* Motion: every tool is rigid. ``translate(d)`` (d a scalar = dz, or a 3-vector) moves it,
  ``position`` / ``set_position(p)`` read and set its reference point (punch: the tip; die:
  the centre of its top surface; holder: the centre of its bottom surface; meshed tool: its
  translation). ``PrescribedMotion`` gives the smooth punch stroke; the tool velocity for
  friction is the change of ``position`` over the step.

Analytic tools are solids of revolution about a vertical axis through ``center`` (x, y):
their signed distance is the 2-D signed distance of the meridian profile in (r, z), which is
exact for a surface of revolution. The profiles are chains of segments and circular arcs
(``_profile_sdf``); all corners are convex and all other joins tangent.

Any other rigid tool is a ``MeshedTool``: a triangulated surface (gmsh .msh via meshio, or
arrays) with outward normals. The closest triangle is found exactly by a bounding-volume
hierarchy over the triangles (median split, numba), descended nearest child first with the
subtrees farther than the best distance so far pruned, and the exact point–triangle projection
(Ericson §5.1.5). The sign comes from the angle-weighted pseudo-normal of the closest feature
(face, edge or vertex; Bærentzen & Aanæs 2005), exact for a closed, consistently oriented
surface. For the solver's loop, ``neighbours(points, radius)`` builds Verlet lists (every
triangle within ``radius``, same BVH) and ``query(points, neighbours)`` evaluates over them
only; rebuild them when a node has moved by more than the skin. (A k-nearest-centroid search
with scipy's cKDTree was tried first: its exactness bound, the k-th centroid distance minus the
largest triangle radius, fails for every point farther than a triangle size from the surface
and on graded meshes, and with its ball-search fallback it was 3–8× slower than the BVH.)

No numba threads: the solver's parallelism is MPI (one rank per core); each rank queries its
own nodes.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

__all__ = ["Punch", "Die", "BlankHolder", "MeshedTool", "PrescribedMotion", "HemisphereTooling",
           "ToolMeshError", "smooth_step"]

_SEG, _ARC = 0, 1
_TINY = 1e-12          # mm: below this |g| the surface normal is returned instead of (x − q)/g


class ToolMeshError(ValueError):
    """A tool surface mesh is missing, unreadable, degenerate or wrongly oriented."""


# ============================================================================ profile kernel
# A profile piece is one row of PROFILE_COLUMNS = 19 numbers:
#   segment: [0, r0, z0, r1, z1, nr, nz, 1/L², 0, ps_r, ps_z, pe_r, pe_z, 0, 0, 0, 0, 0, 0]
#            (n: outward normal, L the length)
#   arc:     [1, cr, cz, rho, th0, th1, s, cos β, 0, ps_r, ps_z, pe_r, pe_z,
#             m_r, m_z, e0_r, e0_z, e1_r, e1_z]
#            (th0 < th1, CCW; s = +1 if the material is inside the circle, −1 if outside;
#            m = (cos, sin) of the mid-angle (th0 + th1)/2, β = (th1 − th0)/2 the half-opening,
#            e0, e1 the end points at th0, th1)
# ps/pe: unit pseudo-normals at the start/end point (mean of the normals of the two pieces
# that meet there; the piece's own normal where it ends on the axis).
PROFILE_COLUMNS = 19

@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _profile_sdf(r, z, P):
    """Signed distance of (r, z) to the profile P: (g, nr, nz, qr, qz).

    Each piece's closest point, the nearest kept. A segment: the projection t = (p − p0)·d/L²
    clipped to [0, 1]. An arc of centre c, radius ρ, mid-direction m and half-opening β: with
    v = p − c, the closest point of the full circle is c + ρ v/|v|, on the arc iff the angle
    between v and m is at most β, i.e. v·m ≥ |v| cos β (exact for β ≤ π, no trigonometric
    function per point); otherwise the nearer end point.
    """
    best = np.inf
    bqr = bqz = bnr = bnz = 0.0
    bend = False
    for k in range(P.shape[0]):
        if P[k, 0] == _SEG:
            r0, z0, r1, z1 = P[k, 1], P[k, 2], P[k, 3], P[k, 4]
            dr, dz = r1 - r0, z1 - z0
            t = ((r - r0) * dr + (z - z0) * dz) * P[k, 7]
            nr, nz = P[k, 5], P[k, 6]
            end = True
            if t <= 0.0:
                t = 0.0
                nr, nz = P[k, 9], P[k, 10]
            elif t >= 1.0:
                t = 1.0
                nr, nz = P[k, 11], P[k, 12]
            else:
                end = False
            qr, qz = r0 + t * dr, z0 + t * dz
        else:
            cr, cz, rho, s = P[k, 1], P[k, 2], P[k, 3], P[k, 6]
            vr, vz = r - cr, z - cz
            lv = math.sqrt(vr * vr + vz * vz)
            if lv > 0.0:
                ur, uz = vr / lv, vz / lv
            else:
                ur, uz = P[k, 13], P[k, 14]          # the centre: every direction is as near
            if ur * P[k, 13] + uz * P[k, 14] >= P[k, 7]:
                end = False
                nr, nz = s * ur, s * uz
                qr, qz = cr + rho * ur, cz + rho * uz
            else:
                # nearer end point
                e0r, e0z, e1r, e1z = P[k, 15], P[k, 16], P[k, 17], P[k, 18]
                if (r - e0r) ** 2 + (z - e0z) ** 2 <= (r - e1r) ** 2 + (z - e1z) ** 2:
                    qr, qz = e0r, e0z
                    nr, nz = P[k, 9], P[k, 10]
                else:
                    qr, qz = e1r, e1z
                    nr, nz = P[k, 11], P[k, 12]
                end = True
        d2 = (r - qr) ** 2 + (z - qz) ** 2
        if d2 < best:
            best = d2
            bqr, bqz, bnr, bnz, bend = qr, qz, nr, nz, end
    d = math.sqrt(best)
    s = (r - bqr) * bnr + (z - bqz) * bnz
    g = d if s >= 0.0 else -d
    if bend and d > _TINY:
        bnr, bnz = (r - bqr) / g, (z - bqz) / g
    return g, bnr, bnz, bqr, bqz


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _axisym_point(px, py, pz, cx, cy, z0, P):
    """Signed gap, outward normal and closest point of one point (px, py, pz) to the solid of
    revolution of the profile P (local z from z0) about the vertical axis through (cx, cy):
    (g, nx, ny, nz, qx, qy, qz)."""
    dx, dy = px - cx, py - cy
    r = math.sqrt(dx * dx + dy * dy)
    if r > 0.0:
        ex, ey = dx / r, dy / r
    else:
        ex, ey = 1.0, 0.0      # on the axis every meridian is as good: take +x
    g, nr, nz, qr, qz = _profile_sdf(r, pz - z0, P)
    return g, nr * ex, nr * ey, nz, cx + qr * ex, cy + qr * ey, z0 + qz


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _axisym_gap(X, cx, cy, z0, P, g, n, q):
    """:func:`_axisym_point` for the points X (n, 3): fills g, n, q."""
    for i in range(X.shape[0]):
        g[i], n[i, 0], n[i, 1], n[i, 2], q[i, 0], q[i, 1], q[i, 2] = _axisym_point(
            X[i, 0], X[i, 1], X[i, 2], cx, cy, z0, P)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _axisym_gap_at_nodes(x, nodes, cx, cy, z0, P, g, n):
    """:func:`_axisym_point` for the nodes ``nodes`` of the flat position vector x (3N,), read
    in place (no gathered copy): fills g (m,) and n (m, 3)."""
    for c in range(nodes.shape[0]):
        i = 3 * nodes[c]
        g[c], n[c, 0], n[c, 1], n[c, 2], _, _, _ = _axisym_point(
            x[i], x[i + 1], x[i + 2], cx, cy, z0, P)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _axisym_box_distance(X, cx, cy, z0, rmin, rmax, zmin, zmax, out):
    """Distance in the meridian plane from each point to the profile's (r, z) box."""
    for i in range(X.shape[0]):
        dx, dy = X[i, 0] - cx, X[i, 1] - cy
        r = math.sqrt(dx * dx + dy * dy)
        z = X[i, 2] - z0
        a = max(rmin - r, 0.0, r - rmax)
        b = max(zmin - z, 0.0, z - zmax)
        out[i] = math.sqrt(a * a + b * b)


def _profile(pieces):
    """Pieces [('seg', (r0, z0), (r1, z1)) | ('arc', (cr, cz), rho, th0, th1, s)] listed
    counter-clockwise (material on the left) → (P array, (rmin, rmax, zmin, zmax))."""
    rows, ends = [], []
    for p in pieces:
        row = np.zeros(PROFILE_COLUMNS)
        if p[0] == "seg":
            (r0, z0), (r1, z1) = p[1], p[2]
            L = math.hypot(r1 - r0, z1 - z0)
            nr, nz = (z1 - z0) / L, -(r1 - r0) / L       # right of the direction = outward
            row[:8] = (_SEG, r0, z0, r1, z1, nr, nz, 1.0 / (L * L))
            ends.append(((r0, z0), (nr, nz), (r1, z1), (nr, nz)))
        else:
            (cr, cz), rho, th0, th1, s = p[1], p[2], p[3], p[4], p[5]
            if not 0.0 < th1 - th0 <= 2.0 * math.pi:
                raise ValueError(f"profile arc from {th0} to {th1} rad: needs th0 < th1 <= th0 + 2π")
            half, mid = 0.5 * (th1 - th0), 0.5 * (th0 + th1)
            a = (cr + rho * math.cos(th0), cz + rho * math.sin(th0))
            b = (cr + rho * math.cos(th1), cz + rho * math.sin(th1))
            row[:8] = (_ARC, cr, cz, rho, th0, th1, s, math.cos(half))
            row[13:19] = (math.cos(mid), math.sin(mid), *a, *b)
            ends.append((a, (s * math.cos(th0), s * math.sin(th0)),
                         b, (s * math.cos(th1), s * math.sin(th1))))
        rows.append(row)
    # pseudo-normals: average with the neighbour sharing the end point
    scale = max(max(abs(v) for e in ends for v in (*e[0], *e[2])), 1.0)
    for k, (a, na, b, nb) in enumerate(ends):
        for col, (pt, nn) in ((9, (a, na)), (11, (b, nb))):
            acc = np.array(nn, dtype=float)
            for j, (a2, na2, b2, nb2) in enumerate(ends):
                if j == k:
                    continue
                for pt2, nn2 in ((a2, na2), (b2, nb2)):
                    if math.hypot(pt[0] - pt2[0], pt[1] - pt2[1]) <= 1e-12 * scale:
                        acc += nn2
            acc /= np.linalg.norm(acc)
            rows[k][col:col + 2] = acc
    P = np.ascontiguousarray(np.array(rows))
    pts = np.array([e[0] for e in ends] + [e[2] for e in ends])
    rmin, rmax = pts[:, 0].min(), pts[:, 0].max()
    zmin, zmax = pts[:, 1].min(), pts[:, 1].max()
    for row in rows:                                  # arcs may bulge beyond their end points
        if row[0] == _ARC:
            cr, cz, rho, th0, th1 = row[1:6]
            for th in (-math.pi, -0.5 * math.pi, 0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi):
                if (th - th0) % (2 * math.pi) <= th1 - th0:
                    x, y = cr + rho * math.cos(th), cz + rho * math.sin(th)
                    rmin, rmax, zmin, zmax = min(rmin, x), max(rmax, x), min(zmin, y), max(zmax, y)
    return P, (max(rmin, 0.0), rmax, zmin, zmax)


def _as_points(points):
    X = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if X.ndim == 1 and X.size == 3:
        X = X.reshape(1, 3)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"query points must have shape (n, 3), got {X.shape}")
    return X


def _positive(name, value):
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a positive length in mm, got {value!r}")
    return v


def _translation(d):
    a = np.asarray(d, dtype=float)
    if a.ndim == 0:
        return np.array([0.0, 0.0, float(a)])
    if a.shape != (3,):
        raise ValueError(f"a translation is a scalar dz or a 3-vector, got shape {a.shape}")
    return a.copy()


# ============================================================================ analytic tools

class _AxisymmetricTool:
    """Common part of the analytic tools: a profile in (r, z) about the axis (cx, cy), local z
    measured from the reference height ``_z_ref``."""

    def _local_profile(self):          # → list of pieces (implemented by each tool)
        raise NotImplementedError

    def _profile_cached(self):
        key = self._geometry_key()
        cache = getattr(self, "_cache", None)
        if cache is None or cache[0] != key:
            self._cache = (key, *_profile(self._local_profile()))
        return self._cache[1], self._cache[2]

    # reference point ----------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        return np.array([self.center[0], self.center[1], self._z_ref])

    def set_position(self, p):
        """Move the reference point to p: a height (scalar) or a 3-vector. The vector case is
        translate(p − position) in Python floats (the same IEEE operations, without numpy's
        small arrays: the solver calls it every step)."""
        a = np.asarray(p, dtype=float)
        if a.ndim == 0:
            self.translate(float(a) - self._z_ref)
            return
        px, py, pz = _translation(a).tolist()
        cx, cy = float(self.center[0]), float(self.center[1])
        self.center = (cx + (px - cx), cy + (py - cy))
        self._z_ref = self._z_ref + (pz - self._z_ref)

    def translate(self, d):
        """Rigid translation by d: a scalar dz or a 3-vector (x, y move the axis)."""
        t = _translation(d)
        self.center = (float(self.center[0] + t[0]), float(self.center[1] + t[1]))
        self._z_ref = self._z_ref + float(t[2])
        return self

    # queries ------------------------------------------------------------------------------
    def gap(self, points):
        """(g, n, closest) for the query points (n, 3); see the module docstring."""
        X = _as_points(points)
        P, _ = self._profile_cached()
        m = X.shape[0]
        g, n, q = np.empty(m), np.empty((m, 3)), np.empty((m, 3))
        _axisym_gap(X, float(self.center[0]), float(self.center[1]), float(self._z_ref), P, g, n, q)
        return g, n, q

    def gap_at_nodes(self, x, nodes, g, n, neighbours=None):
        """The solver's per-step query: g and n as :meth:`gap` for the nodes ``nodes`` of the
        flat position vector x (3N,), written into g (m,) and n (m, 3) (no copy of the points,
        no allocation). ``neighbours``: unused (the meshed tools' Verlet lists)."""
        P, _ = self._profile_cached()
        _axisym_gap_at_nodes(x, nodes, float(self.center[0]), float(self.center[1]),
                             float(self._z_ref), P, g, n)

    def bbox(self) -> np.ndarray:
        """Axis-aligned box [[xmin, ymin, zmin], [xmax, ymax, zmax]] in the current position."""
        _, (rmin, rmax, zmin, zmax) = self._profile_cached()
        cx, cy, z0 = self.position
        return np.array([[cx - rmax, cy - rmax, z0 + zmin], [cx + rmax, cy + rmax, z0 + zmax]])

    def candidates(self, points, radius):
        """Indices of the points within ``radius`` of the profile's (r, z) box (tighter than the
        3-D bbox: a die leaves out the points over its opening); a superset of the points
        within ``radius`` of the tool surface."""
        X = _as_points(points)
        _, (rmin, rmax, zmin, zmax) = self._profile_cached()
        d = np.empty(X.shape[0])
        _axisym_box_distance(X, float(self.center[0]), float(self.center[1]), float(self._z_ref),
                             rmin, rmax, zmin, zmax, d)
        return np.flatnonzero(d < float(radius))


@dataclass(eq=False)
class Punch(_AxisymmetricTool):
    """Hemispherical head of ``radius`` R on a cylindrical shank of ``shank_length`` L above
    the equator, closed by a flat top; axis vertical through ``center``, head pointing down
    (−z), lowest point (tip) at ``z_tip``. Moves down with a prescribed stroke."""

    radius: float = 75.0
    shank_length: float = 100.0
    z_tip: float = 0.0
    center: tuple = (0.0, 0.0)
    name: str = "punch"

    def __post_init__(self):
        self.radius = _positive("punch radius", self.radius)
        self.shank_length = _positive("punch shank length", self.shank_length)
        self.center = (float(self.center[0]), float(self.center[1]))
        self.z_tip = float(self.z_tip)

    _z_ref = property(lambda self: self.z_tip, lambda self, v: setattr(self, "z_tip", float(v)))

    def _geometry_key(self):
        return (self.radius, self.shank_length)

    def _local_profile(self):
        R, L = self.radius, self.shank_length
        return [("arc", (0.0, R), R, -0.5 * math.pi, 0.0, +1.0),      # tip → equator
                ("seg", (R, R), (R, R + L)),                           # shank
                ("seg", (R, R + L), (0.0, R + L))]                     # top


@dataclass(eq=False)
class Die(_AxisymmetricTool):
    """Annular die plate: top surface z = ``z_top`` (the stack lies on it), a circular opening
    of ``opening_radius`` (the vertical wall), a toroidal fillet of ``fillet_radius`` joining
    the top to the wall, ``thickness`` below the top and ``outer_radius``. The material is
    below the top surface and outside the opening. Fixed in the hemisphere scene."""

    opening_radius: float = 82.2
    fillet_radius: float = 10.0
    z_top: float = 0.0
    outer_radius: float = 230.0
    thickness: float = 100.0
    center: tuple = (0.0, 0.0)
    name: str = "die"

    def __post_init__(self):
        self.opening_radius = _positive("die opening radius", self.opening_radius)
        self.fillet_radius = _positive("die fillet radius", self.fillet_radius)
        self.outer_radius = _positive("die outer radius", self.outer_radius)
        self.thickness = _positive("die thickness", self.thickness)
        self.center = (float(self.center[0]), float(self.center[1]))
        self.z_top = float(self.z_top)
        if self.outer_radius <= self.opening_radius + self.fillet_radius:
            raise ValueError(f"die outer radius {self.outer_radius} must exceed opening + fillet "
                             f"radius {self.opening_radius + self.fillet_radius}")
        if self.thickness <= self.fillet_radius:
            raise ValueError(f"die thickness {self.thickness} must exceed the fillet radius "
                             f"{self.fillet_radius}")

    _z_ref = property(lambda self: self.z_top, lambda self, v: setattr(self, "z_top", float(v)))

    def _geometry_key(self):
        return (self.opening_radius, self.fillet_radius, self.outer_radius, self.thickness)

    def _local_profile(self):
        Ro, rf, Rout, T = self.opening_radius, self.fillet_radius, self.outer_radius, self.thickness
        return [("seg", (Ro, -T), (Rout, -T)),                         # bottom
                ("seg", (Rout, -T), (Rout, 0.0)),                      # outer side
                ("seg", (Rout, 0.0), (Ro + rf, 0.0)),                  # top (the stack's seat)
                ("arc", (Ro + rf, -rf), rf, 0.5 * math.pi, math.pi, +1.0),   # fillet
                ("seg", (Ro, -rf), (Ro, -T))]                          # opening wall


@dataclass(eq=False)
class BlankHolder(_AxisymmetricTool):
    """Annular plate between ``inner_radius`` and ``outer_radius`` whose bottom surface
    z = ``z_bottom`` presses the stack from above; the material is above it (``thickness``).
    The inner bottom edge is rounded by a toroidal fillet of radius ``fillet_radius`` (0: a
    sharp edge). Moves as a rigid body (force- or gap-controlled by the solver).

    The fillet: real holders have rounded edges, and over it the gap of a node drawn out from
    under the holder opens gradually instead of at a corner.
    """

    inner_radius: float = 94.2
    outer_radius: float = 220.0
    z_bottom: float = 5.2
    thickness: float = 20.0
    center: tuple = (0.0, 0.0)
    name: str = "holder"
    fillet_radius: float = 0.0

    def __post_init__(self):
        self.inner_radius = _positive("holder inner radius", self.inner_radius)
        self.outer_radius = _positive("holder outer radius", self.outer_radius)
        self.thickness = _positive("holder thickness", self.thickness)
        self.center = (float(self.center[0]), float(self.center[1]))
        self.z_bottom = float(self.z_bottom)
        self.fillet_radius = float(self.fillet_radius)
        if self.outer_radius <= self.inner_radius:
            raise ValueError(f"holder outer radius {self.outer_radius} must exceed the inner "
                             f"radius {self.inner_radius}")
        if not 0.0 <= self.fillet_radius < min(self.thickness,
                                               self.outer_radius - self.inner_radius):
            raise ValueError(f"holder fillet radius {self.fillet_radius} must be >= 0 and below "
                             f"the holder's thickness and width")

    _z_ref = property(lambda self: self.z_bottom,
                      lambda self, v: setattr(self, "z_bottom", float(v)))

    def _geometry_key(self):
        return (self.inner_radius, self.outer_radius, self.thickness, self.fillet_radius)

    def _local_profile(self):
        Ri, Ro, T, rf = self.inner_radius, self.outer_radius, self.thickness, self.fillet_radius
        prof = [("seg", (Ri + rf, 0.0), (Ro, 0.0)),                    # bottom (pressing face)
                ("seg", (Ro, 0.0), (Ro, T)),
                ("seg", (Ro, T), (Ri, T)),
                ("seg", (Ri, T), (Ri, rf))]                            # inner edge
        if rf > 0.0:                                                   # fillet, convex
            prof.append(("arc", (Ri + rf, rf), rf, math.pi, 1.5 * math.pi, +1.0))
        return prof


# ============================================================================ meshed tools

@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def closest_barycentric(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p as barycentric weights (wa, wb, wc) and its feature:
    0 face, 1/2/3 vertex a/b/c, 4/5/6 edge ab/bc/ca (Ericson, Real-Time Collision Detection
    §5.1.5: walk of the Voronoi regions of the vertices, edges and face)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0, 1
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return 1.0 - t, t, 0.0, 4
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0, 3
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return 1.0 - t, 0.0, t, 6
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - t, t, 5
    den = 1.0 / (va + vb + vc)
    wb = vb * den
    wc = vc * den
    return 1.0 - wb - wc, wb, wc, 0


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
    if d > _TINY:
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
        self._translation = _translation(translation)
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
                             else _translation(a))

    def translate(self, d):
        self._translation = self._translation + _translation(d)
        return self

    # ------------------------------------------------------------------------ queries
    def bbox(self) -> np.ndarray:
        return self._box + self._translation

    def candidates(self, points, radius):
        """Indices of the points within ``radius`` of the bounding box (a superset of the
        points within ``radius`` of the surface)."""
        X = _as_points(points)
        lo, hi = self.bbox()
        d = np.maximum(np.maximum(lo - X, 0.0), X - hi)
        return np.flatnonzero(np.einsum("ij,ij->i", d, np.maximum(d, 0.0)) < float(radius) ** 2)

    def neighbours(self, points, radius):
        """Verlet lists: (offsets, triangles), the triangles of point i being
        triangles[offsets[i]:offsets[i+1]] — every triangle within ``radius`` of the point
        (exact distance, BVH range search). Pass them to :meth:`query` while the points have
        moved by less than a skin s since: the result is then exact for every point within
        radius − s of the surface (a point with an empty list gets g = +inf)."""
        X = _as_points(points)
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
        X = _as_points(points)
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


# ============================================================================ motion

def smooth_step(tau):
    """τ³(10 − 15τ + 6τ²) for τ clipped to [0, 1] (zero velocity and acceleration at both
    ends; the same ramp as the clamps' "smooth")."""
    if isinstance(tau, float):               # the tools' motion, every step: no numpy
        t = min(max(tau, 0.0), 1.0)
    else:
        t = np.clip(tau, 0.0, 1.0)
    return t ** 3 * (10.0 - 15.0 * t + 6.0 * t ** 2)


@dataclass
class PrescribedMotion:
    """Displacement history u(t) = stroke · s(t/duration) · direction of a tool from its start
    position; s is "smooth" (smooth_step), "linear", or "none" (u = stroke at once). The
    punch of the hemisphere scene: stroke 75 mm along (0, 0, −1)."""

    stroke: float
    duration: float
    direction: tuple = (0.0, 0.0, -1.0)
    ramp: str = "smooth"

    def __post_init__(self):
        self.duration = _positive("motion duration", self.duration)
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or np.linalg.norm(d) == 0.0:
            raise ValueError("motion direction must be a non-zero 3-vector, "
                             f"got {self.direction!r}")
        self.direction = tuple(d / np.linalg.norm(d))
        if self.ramp not in ("smooth", "linear", "none"):
            raise ValueError(f"motion ramp must be 'smooth', 'linear' or 'none', got {self.ramp!r}")

    def _s(self, t):
        tau = float(t) / self.duration
        if self.ramp == "none":
            return 1.0, 0.0
        if self.ramp == "linear":
            return min(max(tau, 0.0), 1.0), (1.0 / self.duration if 0.0 <= tau <= 1.0 else 0.0)
        c = min(max(tau, 0.0), 1.0)
        return float(smooth_step(c)), 30.0 * c * c * (1.0 - c) ** 2 / self.duration

    def displacement(self, t) -> np.ndarray:
        return float(self.stroke) * self._s(t)[0] * np.asarray(self.direction)

    def velocity(self, t) -> np.ndarray:
        return float(self.stroke) * self._s(t)[1] * np.asarray(self.direction)


# ============================================================================ hemisphere set

STEEL_DENSITY = 7.85e-9                 # t/mm³, the default holder material


@dataclass
class HemisphereTooling:
    """Every dimension of the hemisphere forming tools (DESIGN §9), mm. Derived values (None)
    follow the rules given; ``meshes/hemisphere_tooling.py`` meshes the same solids.

    Layout: die top at z = ``die_top``; the stack (``n_plies`` × ``ply_thickness``) lies on it
    from z = die_top + ``stack_offset``; the holder bottom starts ``holder_gap`` above the
    stack top, the punch tip ``punch_gap`` above it; the punch moves ``stroke`` down.
    """

    punch_radius: float = 75.0
    punch_shank: float = 100.0           # cylinder length above the hemisphere's equator
    stroke: float = 75.0
    n_plies: int = 4
    ply_thickness: float = 1.3
    clearance: float = 2.0               # radial clearance punch + stack → die opening
    die_opening_radius: float | None = None   # None: punch radius + stack thickness + clearance
    die_fillet_radius: float = 10.0
    die_outer_radius: float = 230.0      # covers the 300 × 300 blank's corners (r = 212 mm)
    die_thickness: float = 100.0         # deeper than the stroke: the wall is never passed
    die_top: float = 0.0
    holder_inner_radius: float | None = None  # None: die opening + fillet + 2 mm
    holder_outer_radius: float = 220.0
    holder_thickness: float = 20.0
    holder_fillet_radius: float = 5.0    # rounded inner bottom edge of the holder (0: sharp)
    stack_offset: float = 0.0            # gap between the die top and the lowest ply
    holder_gap: float = 0.0              # gap between the stack top and the holder
    punch_gap: float = 1.0               # gap between the stack top and the punch tip

    def __post_init__(self):
        for name in ("punch_radius", "punch_shank", "ply_thickness", "die_fillet_radius",
                     "die_outer_radius", "die_thickness", "holder_outer_radius",
                     "holder_thickness"):
            setattr(self, name, _positive(name.replace("_", " "), getattr(self, name)))
        if int(self.n_plies) < 1:
            raise ValueError(f"n_plies must be >= 1, got {self.n_plies!r}")
        for name in ("clearance", "stack_offset", "holder_gap", "punch_gap", "stroke"):
            if not float(getattr(self, name)) >= 0.0:
                raise ValueError(f"{name} must be >= 0 mm, got {getattr(self, name)!r}")
        if self.opening_radius <= self.punch_radius + self.stack_thickness:
            raise ValueError(f"die opening radius {self.opening_radius} leaves no room for the "
                             f"punch ({self.punch_radius}) and the stack ({self.stack_thickness})")
        if self.holder_inner <= self.opening_radius:
            raise ValueError(f"holder inner radius {self.holder_inner} must exceed the die "
                             f"opening radius {self.opening_radius}")
        rf = float(self.holder_fillet_radius)
        if not 0.0 <= rf < min(self.holder_thickness, self.holder_outer_radius - self.holder_inner):
            raise ValueError(f"holder fillet radius {rf} must be >= 0 and below the holder's "
                             f"thickness {self.holder_thickness} and width "
                             f"{self.holder_outer_radius - self.holder_inner:g}")

    @property
    def stack_thickness(self) -> float:
        return int(self.n_plies) * float(self.ply_thickness)

    @property
    def opening_radius(self) -> float:
        if self.die_opening_radius is not None:
            return float(self.die_opening_radius)
        return self.punch_radius + self.stack_thickness + float(self.clearance)

    @property
    def holder_inner(self) -> float:
        if self.holder_inner_radius is not None:
            return float(self.holder_inner_radius)
        return self.opening_radius + self.die_fillet_radius + 2.0

    @property
    def stack_bottom(self) -> float:
        return float(self.die_top) + float(self.stack_offset)

    @property
    def stack_top(self) -> float:
        return self.stack_bottom + self.stack_thickness

    def ply_z(self, k: int) -> float:
        """Mid-surface height of ply k (0 = lowest, on the die)."""
        return self.stack_bottom + (k + 0.5) * float(self.ply_thickness)

    @property
    def punch_tip(self) -> float:
        """Initial height of the punch tip."""
        return self.stack_top + float(self.punch_gap)

    @property
    def holder_bottom(self) -> float:
        return self.stack_top + float(self.holder_gap)

    def punch(self) -> Punch:
        return Punch(self.punch_radius, self.punch_shank, self.punch_tip)

    def die(self) -> Die:
        return Die(self.opening_radius, self.die_fillet_radius, self.die_top, self.die_outer_radius,
                   self.die_thickness)

    def holder(self) -> BlankHolder:
        return BlankHolder(self.holder_inner, self.holder_outer_radius, self.holder_bottom,
                           self.holder_thickness, fillet_radius=self.holder_fillet_radius)

    def holder_mass(self, density: float = STEEL_DENSITY) -> float:
        """Mass (t) of a solid holder ring of these dimensions,

            m_h = ρ [π (R_o² − R_i²) t_h − (1 − π/4) r_f² · 2π (R_i + r_f (1 − 2/(3(4 − π))))],

        the annulus R_i..R_o of thickness t_h less the material the fillet r_f removes from its
        inner bottom edge (the corner area (1 − π/4) r_f² swept round its centroid, Pappus);
        ρ = 7.85e-9 t/mm³ (steel). The default mass of a force-controlled holder: a real press
        pushes a ring of this order (about 20 kg for the default tooling), and that inertia
        keeps it from rattling on the flange's contact springs."""
        ri, ro, th, rf = self.holder_inner, self.holder_outer_radius, self.holder_thickness, \
            float(self.holder_fillet_radius)
        corner = (1.0 - np.pi / 4.0) * rf * rf
        r_corner = ri + rf * (1.0 - 2.0 / (3.0 * (4.0 - np.pi)))
        return float(density) * (np.pi * (ro * ro - ri * ri) * th - corner * 2.0 * np.pi * r_corner)

    def tools(self):
        """(Punch, Die, BlankHolder) in their initial positions."""
        return self.punch(), self.die(), self.holder()

    def punch_motion(self, duration: float, ramp: str = "smooth") -> PrescribedMotion:
        return PrescribedMotion(float(self.stroke), duration, (0.0, 0.0, -1.0), ramp)
