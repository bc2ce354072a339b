r"""Ply–ply contact: the nodes of one ply against the triangles of its neighbour in the stack
(:func:`ply_contact`, state and Verlet-list search in :class:`ContactPair`; conventions:
:mod:`fenicsx_drape.physics.contact`).

Node to surface: the nodes of ply A against the current (flat) triangles of ply B,
gap = |x_a − c| − (h_a + h_b)/2 with c the closest point of the chosen triangle (the closest
triangle among the Verlet candidates; B's free edges rounded, see :func:`ply_contact`),
weights w = barycentric coordinates of c. The force F on the A node and −w_j F on the
triangle's nodes: action = reaction, total momentum is conserved to round-off. The law is
:func:`fenicsx_drape.physics.contact.law.penalty_friction`. P2 plies are handled through
their 4-triangle subdivision (:func:`surface_triangles`). :func:`neighbour_pairs` makes one
pair per neighbouring couple of plies in the stack and **returns an empty list for a single
ply: the solver then has no ply–ply work at all**.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from fenicsx_drape.physics.contact.law import (ACC_FRICTION, FASTMATH, N_ACC, N_STATS, STAT_ACTIVE,
                                               STAT_MAX_PENETRATION, penalty_friction,
                                               released_friction, tally)
from fenicsx_drape.physics.contact.penalty import ALPHA_PLY, PLY_FRICTION, SKIN
from fenicsx_drape.physics.geometry import U1, U2, U3, closest_barycentric


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def triangle_projection(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """(inside, wa, wb, wc): barycentric weights of p's projection on the plane of abc and
    whether it falls inside the triangle (then it is the closest point)."""
    e1x, e1y, e1z = bx - ax, by - ay, bz - az
    e2x, e2y, e2z = cx - ax, cy - ay, cz - az
    dx, dy, dz = px - ax, py - ay, pz - az
    g11 = e1x * e1x + e1y * e1y + e1z * e1z
    g12 = e1x * e2x + e1y * e2y + e1z * e2z
    g22 = e2x * e2x + e2y * e2y + e2z * e2z
    r1 = dx * e1x + dy * e1y + dz * e1z
    r2 = dx * e2x + dy * e2y + dz * e2z
    det = 1.0 / (g11 * g22 - g12 * g12)
    l1 = (g22 * r1 - g12 * r2) * det
    l2 = (g11 * r2 - g12 * r1) * det
    inside = l1 >= 0.0 and l2 >= 0.0 and l1 + l2 <= 1.0
    return inside, 1.0 - l1 - l2, l1, l2


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def closest_weights(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Barycentric weights (wa, wb, wc) of the closest point of triangle abc to p: the
    projection when it falls inside (the common, branch-predictable case), else Ericson's
    Voronoi-region walk (Real-Time Collision Detection, §5.1.5)."""
    inside, w0, w1, w2 = triangle_projection(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
    if inside:
        return w0, w1, w2
    w0, w1, w2, _ = closest_barycentric(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
    return w0, w1, w2


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def triangle_distance2(px, py, pz, x_b, tri, t):
    """(|p − c|², w0, w1, w2): the squared distance from the point p to its closest point c of
    triangle t (≥ 0) of B and c's barycentric weights. Indices unsigned (geometry.U3): numba
    tests a signed index for negativity at every access."""
    tu = np.uint64(t)
    i0, i1, i2 = U3 * np.uint64(tri[tu, 0]), U3 * np.uint64(tri[tu, 1]), U3 * np.uint64(tri[tu, 2])
    u0, u1, u2 = closest_weights(px, py, pz, x_b[i0], x_b[i0 + U1], x_b[i0 + U2],
                                 x_b[i1], x_b[i1 + U1], x_b[i1 + U2],
                                 x_b[i2], x_b[i2 + U1], x_b[i2 + U2])
    qx = u0 * x_b[i0] + u1 * x_b[i1] + u2 * x_b[i2] - px
    qy = u0 * x_b[i0 + U1] + u1 * x_b[i1 + U1] + u2 * x_b[i2 + U1] - py
    qz = u0 * x_b[i0 + U2] + u1 * x_b[i1 + U2] + u2 * x_b[i2 + U2] - pz
    return qx * qx + qy * qy + qz * qz, u0, u1, u2


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def closest_triangle(px, py, pz, tracked, first, end, cand_tri, cand_d0, motion, reach, tri, x_b):
    """The triangle of B nearest to the point p and p's barycentric weights on it:
    (t, w0, w1, w2), t = −1 when there is none within ``reach``. The triangle ``tracked`` of the
    last evaluation is the first guess (its distance bounds the scan); the candidates
    cand_tri[first:end] (sorted by their distance cand_d0 at the list's build) are scanned,
    stopping where the lower bound cand_d0 − motion exceeds ``reach`` or the best distance, and
    a closer one replaces it. Keeping the tracked triangle while p projects inside it is not
    enough: over a valley of B (concave as seen from p) p projects inside both facets near the
    kink and the other one is closer, so the gap jumped at each change of facet (energy
    without work, tests/test_contact.py)."""
    best = -1
    best_d2 = np.inf
    w0 = w1 = w2 = 0.0
    if tracked >= 0:
        best_d2, w0, w1, w2 = triangle_distance2(px, py, pz, x_b, tri, tracked)
        best = tracked
    for c in range(first, end):
        lb = cand_d0[c] - motion
        if lb > reach or (lb > 0.0 and lb * lb > best_d2):
            break
        t = cand_tri[c]
        if t == tracked:
            continue
        d2, u0, u1, u2 = triangle_distance2(px, py, pz, x_b, tri, t)
        if d2 < best_d2:
            best_d2 = d2
            best = t
            w0, w1, w2 = u0, u1, u2
    return best, w0, w1, w2


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def ply_contact(slaves, cand_ptr, cand_tri, cand_d0, motion, reach, track, tri, x_a, v_a, x_b,
                v_b, mass_a, area_a, m_b_slave, dt, offset, side, lateral_tol, alpha_n, alpha_t,
                mu, damping_ratio, ft, stamp, step, f_a, f_b, pressure_a, stats, acc):
    """Node-to-surface penalty contact of ply A's nodes against ply B's triangles.

    slaves (s,) int: nodes of A; cand_ptr (s+1,), cand_tri: the Verlet candidates of slave s
    are triangles cand_tri[cand_ptr[s]:cand_ptr[s+1]] (rows of tri (n_t, 3), node indices of
    B), sorted by their distance cand_d0 at the build; ``motion`` bounds how much any distance
    has changed since (2δ, δ the largest node motion), so the scan of a slave's list stops
    at the first d0 − motion beyond both ``reach`` and the best distance found (exact, not a
    heuristic). The contact triangle of a slave: the closest candidate (Euclidean distance to
    its closest point; the previous one, track[s], tried first and kept on a tie), stored in
    track[s] (−1: none), so the gap is the distance to B's whole surface, a function of the
    positions only.
    With c the closest point and w its barycentric weights, gap = |x_a − c| − offset along
    u = (x_a − c)/|x_a − c| (= side·n_T over the triangle's interior, n_T the unit normal of
    (x1 − x0) × (x2 − x0); the Euclidean distance keeps the gap continuous across facet kinks),
    side (x_a − c)·n_T − offset behind the mid-surface (over B's interior), |l| − offset
    along l beside B's free edges behind the mid-surface, l = (x_a − c) − ((x_a − c)·n_T) n_T
    the lateral part; no contact when |l| exceeds ``lateral_tol`` (default offset: the free
    edges of B are rounded, radius offset).
    k = alpha_n/(Δt² (1/m_a + 1/m_B,s)) with m_B,s = ``m_b_slave[s]``: the smallest lumped
    master mass of ply B, or with ``ContactPair.local_penalty`` of the master nodes among slave
    s's Verlet candidates (set at each list build, so k is constant along the slave's path
    between builds: the penalty force stays conservative); k_t alike with alpha_t. The force F on the slave
    (f_a) and −w_j F on the triangle's nodes (f_b); v_rel = v_a − Σ w_j v_b,j. State ft (s, 3),
    stamp (s,) per slave (index s, not the node number). pressure_a (N_a,) += f_n/area_a.
    acc (2,) += [friction, damping dissipation]; friction also of the slaves in contact at the
    last evaluation and not at this one
    (:func:`~fenicsx_drape.physics.contact.law.released_friction`), v_rel relative to the
    closest point of the triangle found now (the velocity Σ w_j v_j is continuous over B's
    facets, so the last contact triangle's point differs by O(Δt); none found: v_a).
    """
    stats[:] = 0.0
    inv_dt2 = 1.0 / (dt * dt)
    for s in range(slaves.shape[0]):
        a = np.uint64(slaves[s])
        ea = U3 * a
        px, py, pz = x_a[ea], x_a[ea + U1], x_a[ea + U2]
        best, w0, w1, w2 = closest_triangle(px, py, pz, track[s], cand_ptr[s], cand_ptr[s + 1],
                                            cand_tri, cand_d0, motion, reach, tri, x_b)
        track[s] = best
        if best < 0:
            continue
        bu = np.uint64(best)
        i0, i1, i2 = (U3 * np.uint64(tri[bu, 0]), U3 * np.uint64(tri[bu, 1]),
                      U3 * np.uint64(tri[bu, 2]))
        e1x, e1y, e1z = (x_b[i1] - x_b[i0], x_b[i1 + U1] - x_b[i0 + U1],
                         x_b[i1 + U2] - x_b[i0 + U2])
        e2x, e2y, e2z = (x_b[i2] - x_b[i0], x_b[i2 + U1] - x_b[i0 + U1],
                         x_b[i2 + U2] - x_b[i0 + U2])
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        nl = side / math.sqrt(nx * nx + ny * ny + nz * nz)
        nx *= nl
        ny *= nl
        nz *= nl                                  # unit, pointing from B towards A
        dx = px - (w0 * x_b[i0] + w1 * x_b[i1] + w2 * x_b[i2])
        dy = py - (w0 * x_b[i0 + U1] + w1 * x_b[i1 + U1] + w2 * x_b[i2 + U1])
        dz = pz - (w0 * x_b[i0 + U2] + w1 * x_b[i1 + U2] + w2 * x_b[i2 + U2])
        dn = dx * nx + dy * ny + dz * nz
        if dn - offset >= 0.0:
            continue
        lx, ly, lz = dx - dn * nx, dy - dn * ny, dz - dn * nz
        lat2 = lx * lx + ly * ly + lz * lz
        if lat2 > lateral_tol * lateral_tol:
            continue
        # gap from the Euclidean distance to the closest point (continuous over the kinks
        # between B's facets and around B's free edges, so the penalty energy ½ k p² is
        # continuous and f = k p u is its gradient), along u = (x_a − c)/|x_a − c|; the plane
        # distance dn alone jumps by up to offset·(1 − cos kink) when the slave passes to the
        # next facet. Beside a free edge of B the contact surface is the rounded edge (radius
        # offset): a node that B's edge slides towards is pushed off it gradually; a cut-off
        # there (contact only within offset/4 of the edge, as before) switched a node on at
        # up to 3/4 of the offset deep, energy without work (−3 % on the 4-ply hemisphere,
        # −0.25 % without it). Beside the edge and behind B's mid-surface (dn ≤ 0): the
        # lateral distance only (the rounded edge continued, pushing sideways, never down
        # through B); behind the mid-surface over B's interior (deep): the facet normal.
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dn > 0.0 and dist > 1e-12 * offset:
            g = dist - offset
            if g >= 0.0:
                continue
            nx, ny, nz = dx / dist, dy / dist, dz / dist
        elif lat2 > 1e-24 * offset * offset:
            lat = math.sqrt(lat2)
            g = lat - offset
            nx, ny, nz = lx / lat, ly / lat, lz / lat
        else:
            g = dn - offset
        m = mass_a[ea]
        # k constant per slave between list builds (m_b_slave: the smallest master mass of its
        # candidates at the build): a k that varies along the slave's path, e.g. with its
        # barycentric weights, makes f = k p n non-conservative (sliding at constant p from
        # soft to stiff would store energy without work: -13 % energy balance on the 4-ply
        # hemisphere)
        m_t = m_b_slave[s]
        m_eff = m * m_t / (m + m_t)
        k = alpha_n * m_eff * inv_dt2
        kt = alpha_t * m_eff * inv_dt2
        c_d = 2.0 * damping_ratio * math.sqrt(k * m_eff) if damping_ratio > 0.0 else 0.0
        vx = v_a[ea] - (w0 * v_b[i0] + w1 * v_b[i1] + w2 * v_b[i2])
        vy = v_a[ea + U1] - (w0 * v_b[i0 + U1] + w1 * v_b[i1 + U1] + w2 * v_b[i2 + U1])
        vz = v_a[ea + U2] - (w0 * v_b[i0 + U2] + w1 * v_b[i1 + U2] + w2 * v_b[i2 + U2])
        fx, fy, fz, fn, df, dd, e = penalty_friction(
            g, nx, ny, nz, vx, vy, vz, k, kt, mu, c_d, dt, ft, s, stamp, step)
        f_a[ea] += fx
        f_a[ea + U1] += fy
        f_a[ea + U2] += fz
        f_b[i0] -= w0 * fx
        f_b[i0 + U1] -= w0 * fy
        f_b[i0 + U2] -= w0 * fz
        f_b[i1] -= w1 * fx
        f_b[i1 + U1] -= w1 * fy
        f_b[i1 + U2] -= w1 * fz
        f_b[i2] -= w2 * fx
        f_b[i2 + U1] -= w2 * fy
        f_b[i2 + U2] -= w2 * fz
        pressure_a[a] += fn / area_a[a]
        tally(stats, acc, g, fx, fy, fz, e, df, dd)
    # the slaves that left the contact since the last evaluation: their springs' release
    for s in range(slaves.shape[0]):
        if stamp[s] != step - 1:
            continue
        a = slaves[s]
        t = track[s]
        i0 = i1 = i2 = 0
        w0 = w1 = w2 = 0.0
        if t >= 0:
            i0, i1, i2 = 3 * tri[t, 0], 3 * tri[t, 1], 3 * tri[t, 2]
            w0, w1, w2 = closest_weights(x_a[3 * a], x_a[3 * a + 1], x_a[3 * a + 2],
                                         x_b[i0], x_b[i0 + 1], x_b[i0 + 2],
                                         x_b[i1], x_b[i1 + 1], x_b[i1 + 2],
                                         x_b[i2], x_b[i2 + 1], x_b[i2 + 2])
        m = mass_a[3 * a]
        m_t = m_b_slave[s]
        kt = alpha_t * (m * m_t / (m + m_t)) * inv_dt2
        vx = v_a[3 * a] - (w0 * v_b[i0] + w1 * v_b[i1] + w2 * v_b[i2])
        vy = v_a[3 * a + 1] - (w0 * v_b[i0 + 1] + w1 * v_b[i1 + 1] + w2 * v_b[i2 + 1])
        vz = v_a[3 * a + 2] - (w0 * v_b[i0 + 2] + w1 * v_b[i1 + 2] + w2 * v_b[i2 + 2])
        acc[ACC_FRICTION] += released_friction(vx, vy, vz, kt, dt, ft, s)


@numba.njit(cache=True, fastmath=FASTMATH)
def _candidate_min_mass(cand_ptr, cand_tri, tri, mass_b, n_slaves):
    """Per slave: the smallest lumped mass (entry 3j) of the nodes of its candidate triangles
    (inf for a slave without candidates: it has no contact)."""
    out = np.full(n_slaves, np.inf)
    for s in range(n_slaves):
        for c in range(cand_ptr[s], cand_ptr[s + 1]):
            t = cand_tri[c]
            for q in range(3):
                m = mass_b[3 * tri[t, q]]
                if m < out[s]:
                    out[s] = m
    return out


@numba.njit(cache=True, fastmath=FASTMATH)
def max_displacement(x, x_ref, nodes):
    """max_i |x_i − x_ref,i| over the nodes ``nodes`` of two flat position vectors (3N,): the
    largest motion since the Verlet lists were built (the skin test)."""
    m = 0.0
    for i in nodes:
        dx = x[3 * i] - x_ref[3 * i]
        dy = x[3 * i + 1] - x_ref[3 * i + 1]
        dz = x[3 * i + 2] - x_ref[3 * i + 2]
        d = dx * dx + dy * dy + dz * dz
        if d > m:
            m = d
    return math.sqrt(m)


#: the grid cell of :func:`grid_candidates` as a fraction of the triangles' mean grown box
#: (the largest side of each): smaller cells list each triangle in more of them and give each
#: slave fewer to try
GRID_CELL_FRACTION = 0.5
#: the most grid cells per slave and triangle (a ply pair spread over a large, sparse box gets
#: coarser cells instead of a large empty grid)
GRID_CELLS_PER_ITEM = 4


@numba.njit(cache=True, fastmath=FASTMATH)
def grid_candidates(slaves, tri, x_a, x_b, r_list, ptr):
    """The Verlet list of a ply pair: for every slave s (a node of ply A), the triangles t of
    ply B with |x_s − c_t| ≤ r_list (c_t the closest point of t), sorted by that distance
    (equal distances by triangle number); CSR: fills ptr (s+1,), returns (triangles,
    distances).

    A uniform grid over the slaves' bounding box, its cell GRID_CELL_FRACTION of the mean
    largest side of the triangles' boxes grown by r_list on every side (coarser if that made
    more than GRID_CELLS_PER_ITEM cells per slave and triangle): each triangle is listed in
    the cells its grown box meets, so every triangle within r_list of a slave is listed in
    the slave's own cell; of those, the ones whose grown box holds the slave are measured
    exactly (:func:`triangle_distance2`), once. Linear in the slaves and triangles, no tree."""
    n_t = tri.shape[0]
    n_s = slaves.shape[0]
    ptr[0] = 0
    if n_s == 0 or n_t == 0:
        for s in range(n_s):
            ptr[s + 1] = 0
        return np.empty(0, dtype=np.int64), np.empty(0)
    lo = np.empty((n_t, 3))
    hi = np.empty((n_t, 3))
    side = 0.0
    for t in range(n_t):
        largest = 0.0
        for k in range(3):
            a = x_b[3 * tri[t, 0] + k]
            b = x_b[3 * tri[t, 1] + k]
            c = x_b[3 * tri[t, 2] + k]
            lo[t, k] = min(a, min(b, c)) - r_list
            hi[t, k] = max(a, max(b, c)) + r_list
            largest = max(largest, hi[t, k] - lo[t, k])
        side += largest
    cell = GRID_CELL_FRACTION * side / n_t
    box_lo = np.full(3, np.inf)
    box_hi = np.full(3, -np.inf)
    for s in range(n_s):
        for k in range(3):
            v = x_a[3 * slaves[s] + k]
            box_lo[k] = min(box_lo[k], v)
            box_hi[k] = max(box_hi[k], v)
    dims = np.empty(3, dtype=np.int64)
    while True:
        for k in range(3):
            dims[k] = int((box_hi[k] - box_lo[k]) / cell) + 1
        if dims[0] * dims[1] * dims[2] <= GRID_CELLS_PER_ITEM * (n_s + n_t):
            break
        cell *= 2.0
    n_cells = dims[0] * dims[1] * dims[2]
    # the cells each triangle's grown box meets (none: it is far from every slave)
    first = np.empty((n_t, 3), dtype=np.int64)
    last = np.empty((n_t, 3), dtype=np.int64)
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for t in range(n_t):
        for k in range(3):
            first[t, k] = max(int(math.floor((lo[t, k] - box_lo[k]) / cell)), 0)
            last[t, k] = min(int(math.floor((hi[t, k] - box_lo[k]) / cell)), dims[k] - 1)
        for i in range(first[t, 0], last[t, 0] + 1):
            for j in range(first[t, 1], last[t, 1] + 1):
                for m in range(first[t, 2], last[t, 2] + 1):
                    start[(i * dims[1] + j) * dims[2] + m + 1] += 1
    for q in range(n_cells):
        start[q + 1] += start[q]
    listed = np.empty(start[n_cells], dtype=np.int64)
    fill = start[:n_cells].copy()
    for t in range(n_t):                   # in triangle order: each cell's list ascending
        for i in range(first[t, 0], last[t, 0] + 1):
            for j in range(first[t, 1], last[t, 1] + 1):
                for m in range(first[t, 2], last[t, 2] + 1):
                    q = (i * dims[1] + j) * dims[2] + m
                    listed[fill[q]] = t
                    fill[q] += 1
    # every slave's hits, measured once, at most its cell's list each
    home = np.empty(n_s, dtype=np.int64)
    room = np.zeros(n_s + 1, dtype=np.int64)
    for s in range(n_s):
        q = 0
        for k in range(3):
            q = q * dims[k] + min(int((x_a[3 * slaves[s] + k] - box_lo[k]) / cell), dims[k] - 1)
        home[s] = q
        room[s + 1] = room[s] + start[q + 1] - start[q]
    hit_t = np.empty(room[n_s], dtype=np.int64)
    hit_d = np.empty(room[n_s])
    r2 = r_list * r_list
    for s in range(n_s):
        px, py, pz = x_a[3 * slaves[s]], x_a[3 * slaves[s] + 1], x_a[3 * slaves[s] + 2]
        base = room[s]
        c = base
        for j in range(start[home[s]], start[home[s] + 1]):
            t = listed[j]
            if not (lo[t, 0] <= px <= hi[t, 0] and lo[t, 1] <= py <= hi[t, 1]
                    and lo[t, 2] <= pz <= hi[t, 2]):
                continue
            d2 = triangle_distance2(px, py, pz, x_b, tri, t)[0]
            if d2 <= r2:
                # insertion into the sorted run base .. c (after equal distances)
                d = math.sqrt(d2)
                k = c
                while k > base and hit_d[k - 1] > d:
                    hit_d[k] = hit_d[k - 1]
                    hit_t[k] = hit_t[k - 1]
                    k -= 1
                hit_d[k] = d
                hit_t[k] = t
                c += 1
        ptr[s + 1] = ptr[s] + c - base
    out = np.empty(ptr[n_s], dtype=np.int64)
    dist = np.empty(ptr[n_s])
    for s in range(n_s):
        n = ptr[s + 1] - ptr[s]
        for j in range(n):
            out[ptr[s] + j] = hit_t[room[s] + j]
            dist[ptr[s] + j] = hit_d[room[s] + j]
    return out, dist


def surface_triangles(cell_dofs: np.ndarray) -> np.ndarray:
    """Flat contact triangles (n, 3) of a ply's cells: P1 cells as they are; P2 cells (6 dofs,
    dolfinx/basix order: vertices 0, 1, 2, then the midpoints of edges (1,2), (0,2), (0,1))
    split into 4 triangles with the orientation of the cell."""
    cell_dofs = np.asarray(cell_dofs, dtype=np.int64)
    if cell_dofs.shape[1] == 3:
        return cell_dofs.copy()
    if cell_dofs.shape[1] != 6:
        raise ValueError(f"cells with {cell_dofs.shape[1]} nodes: only P1 (3) and P2 (6)")
    sub = np.array([[0, 5, 4], [5, 1, 3], [4, 3, 2], [3, 4, 5]])
    return cell_dofs[:, sub].reshape(-1, 3)


@dataclass
class ContactPair:
    """Ply–ply contact of the nodes ``slaves`` of ply ``a`` against the triangles of ply ``b``.

    Holds the Verlet candidate list, the friction state (per slave: stored tangential force
    ``ft``, ``stamp``, tracked triangle ``track``) and the statistics. Per step, once::

        pair.evaluate(x_a, v_a, x_b, v_b, mass_a, mass_b, area_a, dt, step, f_a, f_b, p_a)

    which first calls ``update(x_a, x_b)`` (measures the largest motion δ since the last build,
    rebuilds only if ``needs_rebuild``; time in ``search_time``) and then :func:`ply_contact`.
    f_b may receive forces on ghost nodes of B: reverse-scatter (add) it like f_int. In
    parallel the solver decides the rebuild for all ranks (:meth:`motion`), calls
    :meth:`rebuild` and then :meth:`forces`, which reads B only at :meth:`master_nodes_read`.

    The list holds every (slave, triangle) at an exact point–triangle distance ≤ reach +
    2·skin at the last build, reach = √(offset² + lateral_tol²) (the farthest a node in
    contact can be from its triangle). While no node of either ply has moved more than
    δ ≤ skin since, every pair closer than ``reach`` is still listed: every point of a
    triangle is a convex combination of its nodes and moved ≤ δ, the slave moved ≤ δ, so the
    distance changed by ≤ 2δ. ``needs_rebuild`` says when this no longer holds. The build: a
    cKDTree over the triangle centroids gives the triangles whose centroid is within
    R + reach + 2·skin (R the largest centroid–vertex distance), then the exact distance
    filters them. ``side`` = +1/−1: which side of B's triangles (normal (x1−x0)×(x2−x0)) ply A
    lies on; 0 = decide at the first build from the geometry. ``lateral_tol`` (default
    offset): the largest distance beside B's free edges (and in the wedges over convex kinks)
    at which a node still touches B; with the default, the rounded edge of radius offset is
    the whole contact surface there and the penalty energy stays continuous. A smaller value
    cuts contact off beside the edge: a node that B's edge slides under is then switched on
    at depth, which creates energy.
    """

    a: int
    b: int
    slaves: np.ndarray                  # node indices of ply A (owned ones)
    triangles: np.ndarray               # (n_t, 3) node indices of ply B
    offset: float                       # (h_a + h_b)/2
    mu: float = PLY_FRICTION
    skin: float = SKIN                  # mm: the largest motion of any node between builds
    lateral_tol: float | None = None    # None: offset
    side: float = 0.0
    alpha_n: float = ALPHA_PLY
    alpha_t: float = ALPHA_PLY
    damping_ratio: float = 0.0
    # m_B: the smallest master mass of the whole ply B (False, default) or of the slave's Verlet
    # candidates (True: stiffer away from B's free-edge corners). Measured on the 4-ply
    # hemisphere under the old gap-controlled holder: penetration 0.72 -> 0.52 mm, energy
    # -0.25 % once B's free edges were rounded (-10 % before); the ±40° shear stripes seen then
    # came from that holder's pinch. Not re-measured under the force-controlled holder.
    local_penalty: bool = False
    cand_ptr: np.ndarray = field(init=False, repr=False)
    cand_tri: np.ndarray = field(init=False, repr=False)
    ft: np.ndarray = field(init=False, repr=False)
    stamp: np.ndarray = field(init=False, repr=False)
    stats: np.ndarray = field(init=False, repr=False)
    acc: np.ndarray = field(init=False, repr=False)
    n_builds: int = field(init=False, default=0)

    def __post_init__(self):
        self.slaves = np.ascontiguousarray(self.slaves, dtype=np.int64)
        self.triangles = np.ascontiguousarray(self.triangles, dtype=np.int64)
        self.b_nodes = np.unique(self.triangles)
        if self.lateral_tol is None:
            self.lateral_tol = self.offset
        self.reach = math.hypot(self.offset, self.lateral_tol)
        n = self.slaves.size
        self.cand_ptr = np.zeros(n + 1, dtype=np.int64)
        self.cand_tri = np.zeros(0, dtype=np.int64)
        self.ft = np.zeros((n, 3))
        self.stamp = np.full(n, -2, dtype=np.int64)
        self.track = np.full(n, -1, dtype=np.int64)
        self.m_b_slave = np.zeros(0)
        self.stats = np.zeros(N_STATS)
        self.acc = np.zeros(N_ACC)
        self.x_a_ref = None
        self.x_b_ref = None
        self.radius = 0.0
        self.cand_d0 = np.zeros(0)
        self.delta = 0.0
        self.search_time = 0.0

    # search -------------------------------------------------------------------------------------
    def needs_rebuild(self, x_a: np.ndarray, x_b: np.ndarray) -> bool:
        """True before the first build or once any slave or B node moved more than ``skin``
        since it (the largest motion δ is kept in ``delta`` for the evaluation's bounds)."""
        self.delta = self.motion(x_a, x_b, self.slaves, self.b_nodes)
        return self.delta > self.skin

    def motion(self, x_a: np.ndarray, x_b: np.ndarray, nodes_a, nodes_b) -> float:
        """The largest motion of the nodes ``nodes_a`` of ply A and ``nodes_b`` of ply B since
        the last build (inf before the first). In parallel each rank measures the nodes it
        owns and the ranks take the maximum (contact.model.ContactModel), so all rebuild
        together."""
        if self.x_a_ref is None:
            return math.inf
        return max(max_displacement(x_a, self.x_a_ref, nodes_a),
                   max_displacement(x_b, self.x_b_ref, nodes_b))

    def rebuild(self, x_a: np.ndarray, x_b: np.ndarray) -> None:
        """The Verlet list anew from the current positions: every slave's triangles within
        reach + 2 skin (:func:`grid_candidates`), sorted by their distance."""
        pb = x_b.reshape(-1, 3)
        if self.x_a_ref is None:
            # canonical triangle order, by centroid at the first build: the closest-triangle
            # choice breaks ties (a slave over a shared edge or vertex) by list order, and the
            # node numbering — hence the order of surface_triangles — differs between rank
            # counts; sorting by geometry makes 1 and 2 ranks pick the same triangle
            cen = pb[self.triangles].mean(axis=1)
            order = np.lexsort((cen[:, 2], cen[:, 1], cen[:, 0]))
            self.triangles = np.ascontiguousarray(self.triangles[order])
        r_list = self.reach + 2.0 * self.skin
        self.radius = r_list
        self.cand_ptr = np.zeros(self.slaves.size + 1, dtype=np.int64)
        self.cand_tri, self.cand_d0 = grid_candidates(self.slaves, self.triangles, x_a, x_b,
                                                      r_list, self.cand_ptr)
        if self.side == 0.0:
            # which side of B's triangles A lies on: the nearest centroid of each slave
            from scipy.spatial import cKDTree
            pa = x_a.reshape(-1, 3)[self.slaves]
            corners = pb[self.triangles]
            centroids = corners.mean(axis=1)
            _, near = cKDTree(centroids).query(pa)
            c = corners[near]
            nrm = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
            s = float(np.einsum("ij,ij->", pa - centroids[near],
                                nrm / np.linalg.norm(nrm, axis=1)[:, None]))
            self.side = 1.0 if s >= 0.0 else -1.0
        self.x_a_ref = x_a.copy()
        self.x_b_ref = x_b.copy()
        self.delta = 0.0
        self.n_builds += 1

    def update(self, x_a: np.ndarray, x_b: np.ndarray) -> bool:
        """Rebuild the candidate list if needed; True when it was rebuilt. ``evaluate`` calls
        it; the time spent is added to ``search_time`` (s)."""
        t0 = time.perf_counter()
        rebuilt = self.needs_rebuild(x_a, x_b)
        if rebuilt:
            self.rebuild(x_a, x_b)
        self.search_time += time.perf_counter() - t0
        return rebuilt

    def master_nodes_read(self) -> np.ndarray:
        """The nodes of ply B whose x, v :meth:`forces` reads until the next build: those of
        the candidate triangles and of the tracked ones (a tracked triangle may have left the
        list at the build and is still tried first)."""
        rows = np.concatenate([self.cand_tri, self.track[self.track >= 0]])
        return np.unique(self.triangles[rows])

    def pairs(self) -> np.ndarray:
        """The candidate list as (slave index, triangle) rows (for inspection and tests)."""
        counts = np.diff(self.cand_ptr)
        return np.column_stack([np.repeat(np.arange(self.slaves.size), counts), self.cand_tri])

    # forces -------------------------------------------------------------------------------------
    def evaluate(self, x_a, v_a, x_b, v_b, mass_a, mass_b, area_a, dt, step, f_a, f_b,
                 pressure_a) -> None:
        """``update`` (search only if needed), then add the contact forces into f_a and f_b
        and f_n/area into pressure_a (:meth:`forces`)."""
        rebuilt = self.update(x_a, x_b)
        self.forces(x_a, v_a, x_b, v_b, mass_a, mass_b, area_a, dt, step, f_a, f_b, pressure_a,
                    rebuilt)

    def forces(self, x_a, v_a, x_b, v_b, mass_a, mass_b, area_a, dt, step, f_a, f_b,
               pressure_a, rebuilt: bool) -> None:
        """:func:`ply_contact` over the current Verlet list (no search): the contact forces
        into f_a and f_b, f_n/area into pressure_a. It reads x, v of ply B only at the nodes
        of the candidate triangles and of the tracked ones (``track``), of ply A only at the
        slaves. ``rebuilt``: the list was just built (the penalty masses are set again)."""
        if rebuilt or self.m_b_slave.size != self.slaves.size:
            if self.local_penalty:
                self.m_b_slave = _candidate_min_mass(self.cand_ptr, self.cand_tri,
                                                     self.triangles, mass_b, self.slaves.size)
            else:
                self.m_b_slave = np.full(self.slaves.size, float(mass_b[3 * self.b_nodes].min()))
        ply_contact(self.slaves, self.cand_ptr, self.cand_tri, self.cand_d0, 2.0 * self.delta,
                    self.reach, self.track, self.triangles, x_a, v_a, x_b, v_b, mass_a, area_a,
                    self.m_b_slave, dt, self.offset, self.side, self.lateral_tol, self.alpha_n,
                    self.alpha_t, self.mu, self.damping_ratio, self.ft, self.stamp, step, f_a,
                    f_b, pressure_a, self.stats, self.acc)

    @property
    def n_active(self) -> int:
        return int(self.stats[STAT_ACTIVE])

    @property
    def max_penetration(self) -> float:
        return float(self.stats[STAT_MAX_PENETRATION])

    @property
    def friction_dissipation(self) -> float:
        return float(self.acc[ACC_FRICTION])


def neighbour_pairs(z, thickness, slaves, triangles, mu=PLY_FRICTION, **kw) -> list[ContactPair]:
    """One :class:`ContactPair` per neighbouring couple of plies of a stack.

    z, thickness: per ply (the initial heights order the stack); slaves[k]: the (owned) node
    indices of ply k; triangles[k]: its contact triangles (:func:`surface_triangles`). The
    upper ply of each couple gives the nodes, the lower one the triangles; offset (h_a + h_b)/2;
    ``side`` is found from the initial geometry at the first build (unless given in ``kw``).
    **One ply: an empty list** (the solver skips ply–ply contact, search included).
    """
    order = np.argsort(np.asarray(z, dtype=float), kind="stable")
    out = []
    for lo, hi in zip(order[:-1], order[1:]):
        out.append(ContactPair(a=int(hi), b=int(lo), slaves=slaves[hi], triangles=triangles[lo],
                               offset=0.5 * (thickness[hi] + thickness[lo]), mu=mu, **kw))
    return out
