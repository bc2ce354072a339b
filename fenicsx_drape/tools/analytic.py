r"""Exact rigid tools: the punch, die and blank holder of a forming press as solids of
revolution (conventions: :mod:`fenicsx_drape.tools`).

Each is a solid of revolution about a vertical axis through ``center`` (x, y): its signed
distance is the 2-D signed distance of the meridian profile in (r, z), which is exact for a
surface of revolution. The profiles are chains of segments and circular arcs
(``_profile_sdf``); all corners are convex and all other joins tangent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from fenicsx_drape.tools.checks import ON_SURFACE, positive_length, query_points, translation_vector

_SEG, _ARC = 0, 1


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
    if bend and d > ON_SURFACE:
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
        px, py, pz = translation_vector(a).tolist()
        cx, cy = float(self.center[0]), float(self.center[1])
        self.center = (cx + (px - cx), cy + (py - cy))
        self._z_ref = self._z_ref + (pz - self._z_ref)

    def translate(self, d):
        """Rigid translation by d: a scalar dz or a 3-vector (x, y move the axis)."""
        t = translation_vector(d)
        self.center = (float(self.center[0] + t[0]), float(self.center[1] + t[1]))
        self._z_ref = self._z_ref + float(t[2])
        return self

    # queries ------------------------------------------------------------------------------
    def gap(self, points):
        """(g, n, closest) for the query points (n, 3); see the module docstring."""
        X = query_points(points)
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
        X = query_points(points)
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
        self.radius = positive_length("punch radius", self.radius)
        self.shank_length = positive_length("punch shank length", self.shank_length)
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
        self.opening_radius = positive_length("die opening radius", self.opening_radius)
        self.fillet_radius = positive_length("die fillet radius", self.fillet_radius)
        self.outer_radius = positive_length("die outer radius", self.outer_radius)
        self.thickness = positive_length("die thickness", self.thickness)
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
        self.inner_radius = positive_length("holder inner radius", self.inner_radius)
        self.outer_radius = positive_length("holder outer radius", self.outer_radius)
        self.thickness = positive_length("holder thickness", self.thickness)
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

