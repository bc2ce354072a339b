r"""Exact rigid tools: the punch, die and blank holder of a forming press as solids of
revolution (conventions: :mod:`fenicsx_drape.tools`).

Each is a solid of revolution about a vertical axis through ``center`` (x, y): its signed
distance is the 2-D signed distance of the meridian profile in (r, z), which is exact for a
surface of revolution. The profiles are chains of segments and circular arcs
(``_piece_closest``); all corners are convex and all other joins tangent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from fenicsx_drape.physics.geometry import U1, U2, U3
from fenicsx_drape.tools.checks import ON_SURFACE, positive_length, query_points, translation_vector

_SEG, _ARC = 0, 1
#: the starting "nearest so far" squared distance: finite (the loops are compiled without
#: infinities, fastmath), above any squared distance of the scenes' coordinates
FAR = 1e300
#: the closest points' buffer of a query that wants none (0 rows)
NO_POINTS = np.empty((0, 3))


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

#: points per block of :func:`_axisym_gap_at_nodes`, and the rows of its block buffer: the
#: points' r and z, the squared distance to their nearest piece so far and that piece's index
GAP_BLOCK = 64
GB_R, GB_Z, GB_BEST, GB_PIECE = range(4)
GB_ROWS = 4


def gap_block() -> np.ndarray:
    """The block buffer of :func:`_axisym_gap_at_nodes` (one per tool: no allocation per step)."""
    return np.empty(GB_ROWS * GAP_BLOCK)


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _piece_closest(r, z, Pk):
    """Closest point of the profile piece Pk (a row of P) to (r, z) and the normal there, and
    whether it is an end of the piece: (qr, qz, nr, nz, end). A segment: the projection
    t = (p − p0)·d/L² clipped to [0, 1]. An arc of centre c, radius ρ, mid-direction m and
    half-opening β: with v = p − c, the closest point of the full circle is c + ρ v/|v|, on
    the arc iff the angle between v and m is at most β, i.e. v·m ≥ |v| cos β (exact for
    β ≤ π, no trigonometric function per point); otherwise the nearer end point."""
    if Pk[0] == _SEG:
        r0, z0, r1, z1 = Pk[1], Pk[2], Pk[3], Pk[4]
        dr, dz = r1 - r0, z1 - z0
        t = ((r - r0) * dr + (z - z0) * dz) * Pk[7]
        if t <= 0.0:
            return r0, z0, Pk[9], Pk[10], True
        if t >= 1.0:
            return r0 + dr, z0 + dz, Pk[11], Pk[12], True
        return r0 + t * dr, z0 + t * dz, Pk[5], Pk[6], False
    cr, cz, rho, s = Pk[1], Pk[2], Pk[3], Pk[6]
    vr, vz = r - cr, z - cz
    lv = math.sqrt(vr * vr + vz * vz)
    if lv > 0.0:
        inv_lv = 1.0 / lv
        ur, uz = vr * inv_lv, vz * inv_lv
    else:
        ur, uz = Pk[13], Pk[14]          # the centre: every direction is as near
    if ur * Pk[13] + uz * Pk[14] >= Pk[7]:
        return cr + rho * ur, cz + rho * uz, s * ur, s * uz, False
    e0r, e0z, e1r, e1z = Pk[15], Pk[16], Pk[17], Pk[18]
    if (r - e0r) ** 2 + (z - e0z) ** 2 <= (r - e1r) ** 2 + (z - e1z) ** 2:
        return e0r, e0z, Pk[9], Pk[10], True
    return e1r, e1z, Pk[11], Pk[12], True


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _nearer_piece(b, nb, Pk, k):
    """Piece k (the row Pk of the profile) against the first nb points of block b: its closest
    point's squared distance (that of :func:`_piece_closest`, the branches as selects), and
    the piece's index where it is below the point's nearest so far. A function of its own
    with two rows written: LLVM vectorises the loop across the points (with more rows written,
    or inlined, it did not)."""
    n_ = GAP_BLOCK
    fk = float(k)
    if Pk[0] == _SEG:
        r0, z0, r1, z1 = Pk[1], Pk[2], Pk[3], Pk[4]
        dr, dz = r1 - r0, z1 - z0
        il2 = Pk[7]
        for j in range(nb):
            r, z = b[GB_R * n_ + j], b[GB_Z * n_ + j]
            t = ((r - r0) * dr + (z - z0) * dz) * il2
            t = 0.0 if t <= 0.0 else (1.0 if t >= 1.0 else t)
            qr, qz = r0 + t * dr, z0 + t * dz
            d2 = (r - qr) ** 2 + (z - qz) ** 2
            best = b[GB_BEST * n_ + j]
            near = d2 < best
            b[GB_BEST * n_ + j] = d2 if near else best
            b[GB_PIECE * n_ + j] = fk if near else b[GB_PIECE * n_ + j]
    else:
        cr, cz, rho, cb = Pk[1], Pk[2], Pk[3], Pk[7]
        mr, mz = Pk[13], Pk[14]
        e0r, e0z, e1r, e1z = Pk[15], Pk[16], Pk[17], Pk[18]
        for j in range(nb):
            r, z = b[GB_R * n_ + j], b[GB_Z * n_ + j]
            vr, vz = r - cr, z - cz
            lv = math.sqrt(vr * vr + vz * vz)
            pos = lv > 0.0
            inv_lv = 1.0 / (lv if pos else 1.0)
            ur = vr * inv_lv if pos else mr
            uz = vz * inv_lv if pos else mz
            on = ur * mr + uz * mz >= cb
            first = (r - e0r) ** 2 + (z - e0z) ** 2 <= (r - e1r) ** 2 + (z - e1z) ** 2
            qr = cr + rho * ur if on else (e0r if first else e1r)
            qz = cz + rho * uz if on else (e0z if first else e1z)
            d2 = (r - qr) ** 2 + (z - qz) ** 2
            best = b[GB_BEST * n_ + j]
            near = d2 < best
            b[GB_BEST * n_ + j] = d2 if near else best
            b[GB_PIECE * n_ + j] = fk if near else b[GB_PIECE * n_ + j]


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _axisym_gap_at_nodes(x, nodes, cx, cy, z0, P, g, n, q, b):
    """Signed gap, outward normal (and closest point) of the nodes ``nodes`` of the flat position
    vector x (3N,), read in place (no gathered copy), to the solid of revolution of the profile
    P (local z from z0) about the vertical axis through (cx, cy): fills g (m,), n (m, 3) and,
    if q has m rows, q (m, 3) (the solver's per-step query passes none: q of 0 rows); b the
    block buffer (:func:`gap_block`).

    Each piece's closest point (:func:`_piece_closest`), the nearest kept (the first of equal
    ones); the sign of g from the nearest's normal, and at a piece's end (a convex corner) the
    normal (p − q)/g. By blocks of :data:`GAP_BLOCK` nodes: the nodes' (r, z) gathered into
    a block buffer, then per piece one loop over the block finding each node's nearest piece
    (:func:`_nearer_piece`, vectorised across the nodes), then per node that piece's closest
    point and normal again, and g, n (, q) with the meridian direction (x − c)/r."""
    m = nodes.shape[0]
    with_q = q.shape[0] == m
    nb_ = GAP_BLOCK
    for c0 in range(0, m, GAP_BLOCK):
        nb = min(GAP_BLOCK, m - c0)
        for j in range(nb):
            i = np.uint64(nodes[c0 + j]) * U3
            dx, dy = x[i] - cx, x[i + U1] - cy
            b[GB_R * nb_ + j] = math.sqrt(dx * dx + dy * dy)
            b[GB_Z * nb_ + j] = x[i + U2] - z0
            b[GB_BEST * nb_ + j] = FAR
            b[GB_PIECE * nb_ + j] = 0.0
        for k in range(P.shape[0]):
            _nearer_piece(b, nb, P[k], k)
        for j in range(nb):
            i = np.uint64(nodes[c0 + j]) * U3
            dx, dy = x[i] - cx, x[i + U1] - cy
            r, z = b[GB_R * nb_ + j], b[GB_Z * nb_ + j]
            bqr, bqz, bnr, bnz, bend = _piece_closest(r, z, P[int(b[GB_PIECE * nb_ + j])])
            d = math.sqrt(b[GB_BEST * nb_ + j])
            s = (r - bqr) * bnr + (z - bqz) * bnz
            gj = d if s >= 0.0 else -d
            if bend and d > ON_SURFACE:
                inv_g = 1.0 / gj
                bnr, bnz = (r - bqr) * inv_g, (z - bqz) * inv_g
            if r > 0.0:
                inv_r = 1.0 / r
                ex, ey = dx * inv_r, dy * inv_r
            else:
                ex, ey = 1.0, 0.0      # on the axis every meridian is as good: take +x
            c = c0 + j
            g[c] = gj
            n[c, 0] = bnr * ex
            n[c, 1] = bnr * ey
            n[c, 2] = bnz
            if with_q:
                q[c, 0] = cx + bqr * ex
                q[c, 1] = cy + bqr * ey
                q[c, 2] = z0 + bqz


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
        _axisym_gap_at_nodes(X.reshape(-1), np.arange(m, dtype=np.int64), float(self.center[0]),
                             float(self.center[1]), float(self._z_ref), P, g, n, q, gap_block())
        return g, n, q

    def gap_at_nodes(self, x, nodes, g, n, neighbours=None):
        """The solver's per-step query: g and n as :meth:`gap` for the nodes ``nodes`` of the
        flat position vector x (3N,), written into g (m,) and n (m, 3) (no copy of the points,
        no allocation). ``neighbours``: unused (the meshed tools' Verlet lists)."""
        P, _ = self._profile_cached()
        if getattr(self, "_gap_block", None) is None:
            self._gap_block = gap_block()
        _axisym_gap_at_nodes(x, nodes, float(self.center[0]), float(self.center[1]),
                             float(self._z_ref), P, g, n, NO_POINTS, self._gap_block)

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

