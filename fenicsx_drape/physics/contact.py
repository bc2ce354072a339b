r"""Penalty contact with regularised Coulomb friction (shared/DESIGN.md §7; issue 4, item 3).

Solver-agnostic numba kernels over the solver's flat arrays: positions ``x`` and velocities
``v`` node-major, 3 entries per node (entries ``3i, 3i+1, 3i+2`` of node ``i``), lumped mass
per entry ``mass`` (the mass the integrator divides by, i.e. *after* mass scaling). Every
kernel *adds* the contact force acting on the ply nodes into ``f``: it enters the velocity
update like f_ext, v += Δt m⁻¹ (f_ext − f_int + f). (DESIGN §6 writes "− f_contact": with this
module's sign the solver adds ``f``.) Nothing is allocated in the kernels.

Two interactions
----------------
* Tool–ply, node to rigid surface (:func:`tool_contact`, state in :class:`ToolContact`): the
  tool's proximity culling gives the candidate nodes and ``gap(points) -> (g, n, closest)``
  their signed distance g (> 0 outside) and outward unit normal n; the kernel uses the gap
  g − offset, offset = half the ply thickness.
* Ply–ply, node to surface (:func:`ply_contact`, state in :class:`ContactPair`): the nodes of
  ply A against the current (flat) triangles of ply B, gap = |x_a − c| − (h_a + h_b)/2 with
  c the closest point of the chosen triangle (the closest triangle among the Verlet
  candidates; B's free edges rounded, see :func:`ply_contact`), weights w = barycentric
  coordinates of c. The force F on the A node and −w_j F
  on the triangle's nodes: action = reaction, total momentum is conserved to round-off.
  P2 plies are handled through their 4-triangle subdivision (:func:`surface_triangles`).
  :func:`neighbour_pairs` makes one pair per neighbouring couple of plies in the stack and
  **returns an empty list for a single ply: the solver then has no ply–ply work at all**.

The law (both interactions; :func:`_penalty_friction`)
------------------------------------------------------
penetration p = max(0, −gap); normal force f_n = k p (+ optional viscous part −c v_n, with
c = 2ζ√(k m), never adhesive: f_n ≥ 0); tangential: a per-pair spring of stiffness k_t with
elastic predictor and return mapping,

    f_t* = R(f_tₙ₋₁) − k_t Δu_t,   Δu_t = Δt (v_rel − (v_rel·n) n),
    |f_t*| ≤ μ f_n: stick, f_t = f_t*;   else slip, f_t = μ f_n f_t*/|f_t*|,
    slip increment Δs = (|f_t*| − μ f_n)/k_t, friction dissipation D += μ f_n Δs,

with R the rotation of the stored force into the current tangent plane (magnitude kept). The
stored force is per node–tool (or node–pair) and is reset when the pair was not in contact at
the previous evaluation (``stamp[i] == step − 1``; ``step`` must grow by exactly 1 between
evaluations). v_rel is the velocity of the node relative to the tool (or to the triangle
point, Σ w_j v_j): in the solver v_{n+½} at positions x_{n+1}, so Δu_t is the relative
displacement since the last evaluation.

The penalty bound (k must not lower the membrane time step)
-----------------------------------------------------------
Central differences are stable for ω_max Δt ≤ 2. The solver runs at Δt = s·2/ω_m (safety s,
ω_m the highest membrane/bending frequency). A contact spring k on a node of lumped mass m
adds k e eᵀ to the stiffness; for a lumped (diagonal) mass λ_max(M⁻¹(K + k e eᵀ)) ≤ ω_m² + k/m,
so with k = α m/Δt²

    (ω_max Δt)² ≤ (ω_m Δt)² + α = 4 s² + α ≤ 4   ⇔   α ≤ α_max = 4 (1 − s²)

(:func:`penalty_bound`; s = 0.9: α_max = 0.76). The effective safety becomes
√(s² + α/4) (:func:`effective_safety`): α = 0.25 → 0.934, α = 0.1 → 0.914 at s = 0.9, i.e. the
step is not lowered and a margin of 3× (α = 0.25) to 7.6× (α = 0.1) in k remains. The same
bound holds for k_t (normal and tangential springs act on orthogonal directions, so the
node's 3×3 block has eigenvalues k and k_t, not their sum). Defaults: tools α = 0.25; ply–ply
k = α/(Δt² (1/m_a + 1/m_B)) with m_B the smallest nodal mass of ply B and α = 0.1
(``ContactPair.local_penalty``: m_B the smallest among each slave's Verlet candidates, stiffer
away from B's free-edge corners; off by default — on the 4-ply hemisphere with the old
gap-controlled holder it took the penetration only from 0.72 to 0.52 mm; a k that follows the
contact point, e.g. through its barycentric weights, is non-conservative): the rank-one pair term
k(1/m_a + Σw_j²/m_j) ≤ α/Δt²; Gershgorin over several pairs sharing a node gives
at most 2α per pair role, and a node of a middle ply can be slave in one pair, master in the
next and touch a tool: 0.25 + 2·0.1 + 2·0.1 = 0.65 < 0.76 for meshes of similar size; a
master ply much coarser than its slave carries more barycentric weight per node, scale α down
by (h_slave/h_master)²). tests/test_contact.py checks the bound: stable at 0.99 α_max, unstable
at 1.05 α_max.

Penetration scale: p = pressure·Δt²/(α ρ_A): G1151 (ρ_A = 6.3e-10 t/mm²) at Δt = 0.8 µs and
α = 0.25 gives 1e-5 mm per kPa — far below 5 % of the 1.3 mm ply. Over a tool fillet of radius
R a ply under tension T (N/mm) is pressed with p = T/R; at larger steps (stiffness scaling) the
penetration grows with Δt²: with Δt = s Δt_c and α ≤ 4(1 − s²) it scales as s²/(1 − s²), so a
lower safety s buys stiffness cheaply (s = 0.7 instead of 0.9: 4.4× stiffer for 29 % more
steps), which is what demos/hemisphere.toml does.

Energy bookkeeping
------------------
The kernels report per call ``stats`` = [active nodes, max penetration, stored energy
(Σ ½ k p² + |f_t|²/(2k_t)), Σ f_x, Σ f_y, Σ f_z (force on the ply nodes; the tool's reaction is
minus this)] and accumulate ``acc`` = [friction dissipation Σ μ f_n Δs, contact damping
dissipation]. With the solver's work convention (force at tₙ times Δₙ = ½Δt(v_{n−½} + v_{n+½}))
the contact work on the plies W_c = Σ f·Δₙ satisfies W_c = W_tool − ΔE_contact − D_friction −
D_contact_damping, W_tool = Σ_tools (Σ f)·Δx_tool the work the moving tools do (tool
displacement over the same Δₙ), up to a boundary term ≈ ½ Δt f·(v_end − v_start) from the
half-step stagger (the kernel's increment is x_{n+1} − x_n, the solver's Δₙ is centred on tₙ):
it does not accumulate (measured −3.75e-4 = −1.5 Δt/T of D on a 4000-step accelerating slide,
exactly that term), so

    W_ext (gravity, clamps, tools) = U_int + K + E_contact + D_friction + D_damping
                                     (+ D_contact_damping).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from fenicsx_drape.tools import closest_barycentric

#: indices into ``stats`` (overwritten by every kernel call)
STAT_ACTIVE, STAT_MAX_PENETRATION, STAT_ENERGY, STAT_FX, STAT_FY, STAT_FZ = range(6)
N_STATS = 6
#: indices into ``acc`` (accumulated over calls)
ACC_FRICTION, ACC_DAMPING = range(2)
N_ACC = 2

ALPHA_TOOL = 0.25
ALPHA_PLY = 0.1


def penalty_bound(safety: float) -> float:
    """α_max = 4(1 − s²): the largest α in k = α m/Δt² that keeps a node whose other stiffness
    is already at Δt = s·Δt_crit stable under central differences."""
    return 4.0 * (1.0 - safety * safety)


def effective_safety(safety: float, alpha: float) -> float:
    """ω_max Δt / 2 with the contact spring added: √(s² + α/4) (< 1 means stable)."""
    return math.sqrt(safety * safety + 0.25 * alpha)


def penalty_stiffness(mass: float, dt: float, alpha: float = ALPHA_TOOL) -> float:
    """k = α m / Δt² (N/mm) for a node of lumped mass m."""
    return alpha * mass / (dt * dt)


#: fastmath for the contact loops without reassociation: with it, a loop compiled in this process
#: and the same loop loaded from numba's cache gave results differing in the last bits (a
#: checkpoint restart was no longer bitwise the uninterrupted run); contraction, no-NaN/inf and
#: approximate functions keep every result reproducible.
FASTMATH = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"}


# --- the law -------------------------------------------------------------------------------------

@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def _penalty_friction(gap, nx, ny, nz, vx, vy, vz, k, kt, mu, c_damp, dt, ft, i, stamp, step):
    """Force on the node (fx, fy, fz), normal force f_n, friction and damping dissipation of
    this evaluation and the stored energy, for a penetrating pair (gap < 0); updates ft[i]."""
    pen = -gap
    vn = vx * nx + vy * ny + vz * nz
    fn_el = k * pen
    fn = fn_el - c_damp * vn
    if fn < 0.0:
        fn = 0.0
    d_damp = (fn - fn_el) * (-vn) * dt
    # stored tangential force, reset for a new contact, rotated into the current tangent plane
    if stamp[i] != step - 1:
        ft[i, 0] = 0.0
        ft[i, 1] = 0.0
        ft[i, 2] = 0.0
    stamp[i] = step
    ox, oy, oz = ft[i, 0], ft[i, 1], ft[i, 2]
    o2 = ox * ox + oy * oy + oz * oz
    on = ox * nx + oy * ny + oz * nz
    px, py, pz = ox - on * nx, oy - on * ny, oz - on * nz
    if on * on > 1e-24 * o2:                      # the tangent plane turned: keep |f_t|
        p2 = px * px + py * py + pz * pz
        if p2 > 0.0:
            sc = math.sqrt(o2 / p2)
            px *= sc
            py *= sc
            pz *= sc
    # elastic predictor
    kdt = kt * dt
    tx = px - kdt * (vx - vn * nx)
    ty = py - kdt * (vy - vn * ny)
    tz = pz - kdt * (vz - vn * nz)
    tn = math.sqrt(tx * tx + ty * ty + tz * tz)
    lim = mu * fn
    d_fric = 0.0
    inv_kt = 1.0 / kt
    if tn > lim:                                  # slip: return to the Coulomb cone
        sc = lim / tn
        d_fric = lim * (tn - lim) * inv_kt
        tx *= sc
        ty *= sc
        tz *= sc
    ft[i, 0], ft[i, 1], ft[i, 2] = tx, ty, tz
    energy = 0.5 * k * pen * pen + 0.5 * (tx * tx + ty * ty + tz * tz) * inv_kt
    return fn * nx + tx, fn * ny + ty, fn * nz + tz, fn, d_fric, d_damp, energy


# --- tool–ply ----------------------------------------------------------------------------------

@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def _tally(stats, acc, g, fx, fy, fz, energy, d_fric, d_damp):
    """One active contact (gap g < 0, force f on the node) into the call's ``stats`` (zeroed
    at the start of each kernel call) and the accumulated dissipation ``acc``."""
    stats[STAT_ACTIVE] += 1.0
    if -g > stats[STAT_MAX_PENETRATION]:
        stats[STAT_MAX_PENETRATION] = -g
    stats[STAT_ENERGY] += energy
    stats[STAT_FX] += fx
    stats[STAT_FY] += fy
    stats[STAT_FZ] += fz
    acc[ACC_FRICTION] += d_fric
    acc[ACC_DAMPING] += d_damp


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def tool_contact(nodes, gap, normal, v, v_tool, mass, area, dt, offset, alpha_n, alpha_t, mu,
                 damping_ratio, ft, stamp, step, f, pressure, stats, acc):
    """Node-to-rigid-surface penalty contact with regularised Coulomb friction.

    nodes (m,) int: candidate nodes (owned, from the tool's culling); gap (m,): the tool's
    signed distance g of those nodes (> 0 outside, the kernel subtracts ``offset`` = h/2);
    normal (m, 3): outward unit normal n; v (3N,): node velocities (v_{n+½}); v_tool (m, 3) or
    (1, 3): tool velocity at the contact points (one row: a translating tool); mass (3N,):
    lumped mass per entry; area (N,): nodal area (for the pressure); k = alpha_n m/Δt²,
    k_t = alpha_t m/Δt²; damping_ratio ζ: optional normal viscous damping 2ζ√(k m).
    State: ft (N, 3) stored tangential force, stamp (N,) int64 last step in contact (init −2).
    Output: f (3N,) += force on the nodes; pressure (N,) += f_n/area; stats (6,) overwritten;
    acc (2,) += [friction, damping dissipation].
    """
    stats[:] = 0.0
    inv_dt2 = 1.0 / (dt * dt)
    one_row = v_tool.shape[0] == 1
    for c in range(nodes.shape[0]):
        i = nodes[c]
        g = gap[c] - offset
        if g >= 0.0:
            continue
        m = mass[3 * i]
        k = alpha_n * m * inv_dt2
        kt = alpha_t * m * inv_dt2
        r = 0 if one_row else c
        vx = v[3 * i] - v_tool[r, 0]
        vy = v[3 * i + 1] - v_tool[r, 1]
        vz = v[3 * i + 2] - v_tool[r, 2]
        c_d = 2.0 * damping_ratio * math.sqrt(k * m) if damping_ratio > 0.0 else 0.0
        fx, fy, fz, fn, df, dd, e = _penalty_friction(
            g, normal[c, 0], normal[c, 1], normal[c, 2], vx, vy, vz, k, kt, mu, c_d, dt, ft, i,
            stamp, step)
        f[3 * i] += fx
        f[3 * i + 1] += fy
        f[3 * i + 2] += fz
        pressure[i] += fn / area[i]
        _tally(stats, acc, g, fx, fy, fz, e, df, dd)


@dataclass
class ToolContact:
    """State of one tool's contact with one ply (the per node–tool stick springs).

    ``evaluate`` wraps :func:`tool_contact`; ``stats``/``acc`` as documented there. Create one
    per (tool, ply); ``n_nodes`` = local nodes of the ply (owned + ghosts; only owned nodes
    should be candidates)."""

    n_nodes: int
    mu: float
    offset: float                       # half the ply thickness
    alpha_n: float = ALPHA_TOOL
    alpha_t: float = ALPHA_TOOL
    damping_ratio: float = 0.0
    ft: np.ndarray = field(init=False, repr=False)
    stamp: np.ndarray = field(init=False, repr=False)
    stats: np.ndarray = field(init=False, repr=False)
    acc: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.ft = np.zeros((self.n_nodes, 3))
        self.stamp = np.full(self.n_nodes, -2, dtype=np.int64)
        self.stats = np.zeros(N_STATS)
        self.acc = np.zeros(N_ACC)

    def evaluate(self, nodes, gap, normal, v, v_tool, mass, area, dt, step, f, pressure):
        v_tool = np.asarray(v_tool, dtype=float).reshape(-1, 3)
        tool_contact(nodes, gap, normal, v, v_tool, mass, area, dt, self.offset, self.alpha_n,
                     self.alpha_t, self.mu, self.damping_ratio, self.ft, self.stamp, step, f,
                     pressure, self.stats, self.acc)

    @property
    def n_active(self) -> int:
        return int(self.stats[STAT_ACTIVE])

    @property
    def max_penetration(self) -> float:
        return float(self.stats[STAT_MAX_PENETRATION])

    @property
    def friction_dissipation(self) -> float:
        return float(self.acc[ACC_FRICTION])

    @property
    def tool_force(self) -> np.ndarray:
        """The reaction on the tool (minus the force on the ply), last evaluation."""
        return -self.stats[STAT_FX:STAT_FZ + 1].copy()


# --- ply–ply: geometry ----------------------------------------------------------------------------

@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def _projection(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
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
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Barycentric weights (wa, wb, wc) of the closest point of triangle abc to p: the
    projection when it falls inside (the common, branch-predictable case), else Ericson's
    Voronoi-region walk (Real-Time Collision Detection, §5.1.5)."""
    inside, w0, w1, w2 = _projection(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
    if inside:
        return w0, w1, w2
    w0, w1, w2, _ = closest_barycentric(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
    return w0, w1, w2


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
    heuristic). The contact triangle of a slave: its previous one, track[s], as long as the
    slave's projection stays inside it (a triangle containing the projection is the closest
    one on a surface that does not fold back within the contact reach), else the closest
    candidate (Euclidean distance to its closest point), then stored in track[s] (−1: none).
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
    """
    stats[:] = 0.0
    inv_dt2 = 1.0 / (dt * dt)
    for s in range(slaves.shape[0]):
        a = slaves[s]
        px, py, pz = x_a[3 * a], x_a[3 * a + 1], x_a[3 * a + 2]
        best = -1
        best_d2 = np.inf
        w0 = w1 = w2 = 0.0
        t = track[s]
        if t >= 0:
            i0, i1, i2 = 3 * tri[t, 0], 3 * tri[t, 1], 3 * tri[t, 2]
            inside, u0, u1, u2 = _projection(px, py, pz, x_b[i0], x_b[i0 + 1], x_b[i0 + 2],
                                             x_b[i1], x_b[i1 + 1], x_b[i1 + 2],
                                             x_b[i2], x_b[i2 + 1], x_b[i2 + 2])
            if inside:
                best = t
                w0, w1, w2 = u0, u1, u2
        for c in range(cand_ptr[s], cand_ptr[s + 1] if best < 0 else 0):   # else: no scan
            lb = cand_d0[c] - motion
            if lb > reach or (lb > 0.0 and lb * lb > best_d2):
                break
            t = cand_tri[c]
            i0, i1, i2 = 3 * tri[t, 0], 3 * tri[t, 1], 3 * tri[t, 2]
            u0, u1, u2 = _closest_on_triangle(px, py, pz, x_b[i0], x_b[i0 + 1], x_b[i0 + 2],
                                              x_b[i1], x_b[i1 + 1], x_b[i1 + 2],
                                              x_b[i2], x_b[i2 + 1], x_b[i2 + 2])
            qx = u0 * x_b[i0] + u1 * x_b[i1] + u2 * x_b[i2] - px
            qy = u0 * x_b[i0 + 1] + u1 * x_b[i1 + 1] + u2 * x_b[i2 + 1] - py
            qz = u0 * x_b[i0 + 2] + u1 * x_b[i1 + 2] + u2 * x_b[i2 + 2] - pz
            d2 = qx * qx + qy * qy + qz * qz
            if d2 < best_d2:
                best_d2 = d2
                best = t
                w0, w1, w2 = u0, u1, u2
        track[s] = best
        if best < 0:
            continue
        i0, i1, i2 = 3 * tri[best, 0], 3 * tri[best, 1], 3 * tri[best, 2]
        e1x, e1y, e1z = x_b[i1] - x_b[i0], x_b[i1 + 1] - x_b[i0 + 1], x_b[i1 + 2] - x_b[i0 + 2]
        e2x, e2y, e2z = x_b[i2] - x_b[i0], x_b[i2 + 1] - x_b[i0 + 1], x_b[i2 + 2] - x_b[i0 + 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        nl = side / math.sqrt(nx * nx + ny * ny + nz * nz)
        nx *= nl
        ny *= nl
        nz *= nl                                  # unit, pointing from B towards A
        dx = px - (w0 * x_b[i0] + w1 * x_b[i1] + w2 * x_b[i2])
        dy = py - (w0 * x_b[i0 + 1] + w1 * x_b[i1 + 1] + w2 * x_b[i2 + 1])
        dz = pz - (w0 * x_b[i0 + 2] + w1 * x_b[i1 + 2] + w2 * x_b[i2 + 2])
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
        m = mass_a[3 * a]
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
        vx = v_a[3 * a] - (w0 * v_b[i0] + w1 * v_b[i1] + w2 * v_b[i2])
        vy = v_a[3 * a + 1] - (w0 * v_b[i0 + 1] + w1 * v_b[i1 + 1] + w2 * v_b[i2 + 1])
        vz = v_a[3 * a + 2] - (w0 * v_b[i0 + 2] + w1 * v_b[i1 + 2] + w2 * v_b[i2 + 2])
        fx, fy, fz, fn, df, dd, e = _penalty_friction(
            g, nx, ny, nz, vx, vy, vz, k, kt, mu, c_d, dt, ft, s, stamp, step)
        f_a[3 * a] += fx
        f_a[3 * a + 1] += fy
        f_a[3 * a + 2] += fz
        f_b[i0] -= w0 * fx
        f_b[i0 + 1] -= w0 * fy
        f_b[i0 + 2] -= w0 * fz
        f_b[i1] -= w1 * fx
        f_b[i1 + 1] -= w1 * fy
        f_b[i1 + 2] -= w1 * fz
        f_b[i2] -= w2 * fx
        f_b[i2 + 1] -= w2 * fy
        f_b[i2 + 2] -= w2 * fz
        pressure_a[a] += fn / area_a[a]
        _tally(stats, acc, g, fx, fy, fz, e, df, dd)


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
    m = 0.0
    for i in nodes:
        dx = x[3 * i] - x_ref[3 * i]
        dy = x[3 * i + 1] - x_ref[3 * i + 1]
        dz = x[3 * i + 2] - x_ref[3 * i + 2]
        d = dx * dx + dy * dy + dz * dz
        if d > m:
            m = d
    return math.sqrt(m)


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def _point_triangle_d2(x_a, a, x_b, tri, t):
    i0, i1, i2 = 3 * tri[t, 0], 3 * tri[t, 1], 3 * tri[t, 2]
    px, py, pz = x_a[3 * a], x_a[3 * a + 1], x_a[3 * a + 2]
    u0, u1, u2 = _closest_on_triangle(px, py, pz, x_b[i0], x_b[i0 + 1], x_b[i0 + 2],
                                      x_b[i1], x_b[i1 + 1], x_b[i1 + 2],
                                      x_b[i2], x_b[i2 + 1], x_b[i2 + 2])
    qx = u0 * x_b[i0] + u1 * x_b[i1] + u2 * x_b[i2] - px
    qy = u0 * x_b[i0 + 1] + u1 * x_b[i1 + 1] + u2 * x_b[i2 + 1] - py
    qz = u0 * x_b[i0 + 2] + u1 * x_b[i1 + 2] + u2 * x_b[i2 + 2] - pz
    return qx * qx + qy * qy + qz * qz


@numba.njit(cache=True, fastmath=FASTMATH)
def _filter_candidates(slaves, near, n_tri, tri, x_a, x_b, r_list, ptr):
    """CSR list of the triangles among ``near`` (kd-tree hits, n_tri = missing) whose exact
    distance to the slave is ≤ r_list, each slave's sorted by that distance; fills ptr
    (s+1,), returns (triangles, distances)."""
    r2 = r_list * r_list
    ptr[0] = 0
    for s in range(slaves.shape[0]):
        c = 0
        for j in range(near.shape[1]):
            t = near[s, j]
            if t < n_tri and _point_triangle_d2(x_a, slaves[s], x_b, tri, t) <= r2:
                c += 1
        ptr[s + 1] = ptr[s] + c
    out = np.empty(ptr[-1], dtype=np.int64)
    dist = np.empty(ptr[-1])
    for s in range(slaves.shape[0]):
        c = ptr[s]
        for j in range(near.shape[1]):
            t = near[s, j]
            if t < n_tri:
                d2 = _point_triangle_d2(x_a, slaves[s], x_b, tri, t)
                if d2 <= r2:
                    # insertion into the sorted run ptr[s] .. c
                    d = math.sqrt(d2)
                    k = c
                    while k > ptr[s] and dist[k - 1] > d:
                        dist[k] = dist[k - 1]
                        out[k] = out[k - 1]
                        k -= 1
                    dist[k] = d
                    out[k] = t
                    c += 1
    return out, dist


@numba.njit(cache=True, fastmath=FASTMATH)
def max_displacement2(x_a, x_a_ref, nodes_a, x_b, x_b_ref, nodes_b):
    return max(max_displacement(x_a, x_a_ref, nodes_a), max_displacement(x_b, x_b_ref, nodes_b))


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
    mu: float = 0.2
    skin: float = 0.25                  # mm: the largest motion of any node between builds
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
        self._k_query = 16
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
        owns and the ranks take the maximum (solver.ContactModel), so all rebuild together."""
        if self.x_a_ref is None:
            return math.inf
        return max_displacement2(x_a, self.x_a_ref, nodes_a, x_b, self.x_b_ref, nodes_b)

    def rebuild(self, x_a: np.ndarray, x_b: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        pa = x_a.reshape(-1, 3)[self.slaves]
        pb = x_b.reshape(-1, 3)
        if self.x_a_ref is None:
            # canonical triangle order, by centroid at the first build: the closest-triangle
            # choice breaks ties (a slave over a shared edge or vertex) by list order, and the
            # node numbering — hence the order of surface_triangles — differs between rank
            # counts; sorting by geometry makes 1 and 2 ranks pick the same triangle
            cen = pb[self.triangles].mean(axis=1)
            order = np.lexsort((cen[:, 2], cen[:, 1], cen[:, 0]))
            self.triangles = np.ascontiguousarray(self.triangles[order])
        corners = pb[self.triangles]                       # (n_t, 3, 3)
        centroids = corners.mean(axis=1)
        R = float(np.sqrt(((corners - centroids[:, None, :]) ** 2).sum(axis=2)).max())
        r_list = self.reach + 2.0 * self.skin
        self.radius = r_list
        tree_b = cKDTree(centroids)
        n_t = self.triangles.shape[0]
        kq = min(self._k_query, n_t)
        while True:
            _, near = tree_b.query(pa, k=kq, distance_upper_bound=R + r_list)
            near = near.reshape(pa.shape[0], -1)
            if kq >= n_t or not (near[:, -1] < n_t).any():
                break                                      # no row truncated
            kq = min(2 * kq, n_t)
        self._k_query = kq
        self.cand_ptr = np.zeros(self.slaves.size + 1, dtype=np.int64)
        self.cand_tri, self.cand_d0 = _filter_candidates(
            self.slaves, np.ascontiguousarray(near, np.int64), n_t, self.triangles, x_a, x_b,
            r_list, self.cand_ptr)
        if self.side == 0.0:
            # which side of B's triangles A lies on: the nearest centroid of each slave
            _, near = tree_b.query(pa)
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


def neighbour_pairs(z, thickness, slaves, triangles, mu=0.2, **kw) -> list[ContactPair]:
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
