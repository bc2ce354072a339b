r"""Rotation-free yarn bending on the fibre-aligned P1 lattice (docs/method.md §4c).

On the aligned lattice every warp and weft yarn is a chain of lattice edges
(:mod:`fenicsx_drape.model.yarn_lines`), so the yarn curvatures κ11 (warp) and κ22 (weft) of
the fibre-frame law follow from node triplets along each line, with no rotation dofs and no
facet integral (Hamila & Boisse's neighbouring-element curvature for 3-node textile elements).

Hinge. A hinge is a node c of a line with its neighbours a (behind) and b (ahead) and a cross
chord w = x_q − x_p along the other yarn family through c (:class:`~fenicsx_drape.model.
yarn_lines.Hinges`). With the current positions,

    e₀ = x_c − x_a,   e₁ = x_b − x_c,   u = x_b − x_a,   ê = u/|u|,
    w⊥ = w − (ê·w) ê,   m̂ = w⊥/|w⊥|,   b = s m̂       (s = −1 warp, +1 weft),
    K = e₀ × e₁,   β = K·b,   γ = e₀·e₁,   φ = atan2(β, γ),   κ = φ/ℓ,

ℓ the reference Voronoi length ½(|E₀| + |E₁|). b is the unit in-plane vector normal to the yarn
(t × n for the ply normal n = a1 × a2 at the reference), so φ is the turning angle of the yarn
*out of* the ply surface, positive when it turns towards +n (the sign of the seed's
κ_αα = n·x,αα); a yarn curving within the surface (geodesic curvature) has K ∥ n ⟂ b and no
φ. Properties of this measure:

* objective: built from differences, dot and cross products only, so invariant under any
  rigid motion (a proper rotation Q: K → QK, b → Qb, β and γ unchanged);
* exact turning: for a yarn bent in its normal plane, φ is exactly the angle between the two
  segments, so a chain of equal hinges φ = κℓ is a regular polygon: an end moment m gives
  M = m at every hinge, κ = m/D, and the segment directions are those of the circle R = D/m at
  the segment midpoints (the roll-up closes exactly at m = 2πD/L);
* along a smooth curve with equal segments, φ/ℓ = κ(s_c) + O(ℓ²).

Moments (the seed's Eqs. 8–12 on a line): the increments in the fibre frame are scalars along
the yarn, dM = D dκ (D = D11 on warp hinges, D22 on weft hinges, D12 = 0: no twist), summed
Hughes–Winget, M_{n+1} = M_n + D(κ_{n+1} − κ_n), the hinge storing M and κ_n. The yarn
stretch (≈ 1e-8 at C11 = 1e4 N/mm) is neglected in dχ = U⁻¹ dκ U⁻¹ (curvature per reference
length).

Work and force. The bending work of the ply is W = Σ_h A_h M_h κ_h = Σ_h c_h M_h φ_h with
A_h = ℓ_h c_h the reference area a hinge stands for, c_h the width of yarn between the middles
of the gaps to the neighbouring parallel lines (:class:`~fenicsx_drape.model.yarn_lines.Hinges`;
on a uniform lattice Σ_h A_h over one family is the ply's area less the half cells at the
free yarn ends); the internal force is its exact
variation with M held, f_i = Σ_h c_h M_h ∂φ_h/∂x_i:

    dφ = r(γ dβ − β dγ),   r = 1/(β² + γ²),   dγ = e₁·de₀ + e₀·de₁,
    dβ = (e₁ × b)·de₀ + (b × e₀)·de₁ + K·db,
    K·db = G_w·dw + G_u·du,   g = s K⊥/|w⊥|,  K⊥ = K − (K·m̂) m̂,  Pg = g − (ê·g) ê,
    G_w = Pg,   G_u = −[(ê·w) Pg + (g·ê) w⊥]/|u|,

so with A₀ = r(γ e₁ × b − β e₁), A₁ = r(γ b × e₀ − β e₀), A_u = rγ G_u, A_w = rγ G_w:

    ∂φ/∂x_a = −A₀ − A_u,  ∂φ/∂x_c = A₀ − A₁,  ∂φ/∂x_b = A₁ + A_u,  ∂φ/∂x_q = −∂φ/∂x_p = A_w.

(K⊥ = 0 for a yarn bent in its normal plane: the orientation's variation then drops out.)

Ends and clamps. A line's end nodes carry no hinge: a free yarn end is moment-free. A clamped
end (slope = "clamped") gets a hinge whose outer node is a virtual point, the clamp's image of
the reference continuation 2X₀ − X₁ of the first segment, so the clamp prescribes the first
segment's direction; its length is half a Voronoi length (½|E₀|): the hinge stands for the
half segment between the clamp and the first free node, twice an interior hinge's stiffness,
which makes the clamped cantilever converge O(h²) (with a full length it is O(h)).

A clamp's work. The clamp hinges are the support through which a slope clamp holds the
yarns' direction, as the clamped-edge terms of the P2 bending are (physics/bending.py): their
force on the ply's nodes, f_s = Σ_{clamp hinges} c_h M_h ∂φ_h/∂x_i (also in f), is reported
apart (``works`` "slope_clamps", ``support_works``), and the energy balance moves its work
from the internal to the external work, W_s = −Σ f_s·Δ (solver/energy.py). The force on the
virtual node has no node of the ply to act on and is dropped: the energy the clamp hinges
store is the support's, not the ply's. The internal "bending" work is then that of the
interior hinges alone, = Σ ½ A D κ² over them for constant D (to the accuracy of the time
step), whether the clamp is fixed or moves.

Edge moment. A follower moment m per unit reference length about a boundary edge, positive
rolling the edge towards +n, does the virtual work m w δθ on each line ending at the edge,
δθ = (e × δe)·b_out/|e|² the rotation of the end segment e = x_end − x_inner about
b_out = σ b (σ = +1 where the line leaves the ply along +a, −1 where it enters), w the width
of yarn the line end stands for: f_end = −f_inner = m w (b_out × e)/|e|².

Stable step. Linearised about the flat state a hinge is a spring k_h = c_h D_h/ℓ_h on
φ ≈ g_h·y (g = (1/|E₀|, −1/|E₀| − 1/|E₁|, 1/|E₁|) on the normal displacements of a, c, b), so
λ_max ≤ max_i (1/m_i) Σ_h k_h |g_hi| Σ_j |g_hj| (Gershgorin), = 16 D/(ρ_A ℓ⁴) on a uniform
chain, and Δt ≤ 2/√λ_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from mpi4py import MPI

from fenicsx_drape.halo import ExchangeLists, block_entries
from fenicsx_drape.model.yarn_lines import WARP, Hinges
from fenicsx_drape.physics.geometry import U1, U2, U3
from fenicsx_drape.physics.term import EXTERNAL, INTERNAL, Term

#: the sign s of b = s m̂ for each family (b = t × n with n = a1 × a2)
FAMILY_SIGN = np.array([-1.0, 1.0])


# --------------------------------------------------------------------------- the definition

def positions(x, xv, idx):
    """x (n, 3) and virtual points xv (n_v, 3) at node indices idx (≥ n: virtual)."""
    n = len(x)
    idx = np.asarray(idx)
    out = np.empty(idx.shape + (3,))
    real = idx < n
    out[real] = x[idx[real]]
    out[~real] = xv[idx[~real] - n]
    return out


def hinge_frame(xa, xc, xb, xp, xq, s):
    """The vectors of every hinge (module docstring) from arrays (n, 3) of positions and s (n,):
    (e₀, e₁, w, |u|, ê, w⊥, |w⊥|, m̂, b = s m̂, K = e₀ × e₁), the norms as (n, 1). The out-of-plane
    and the in-plane turning angle (:mod:`fenicsx_drape.physics.yarn_inplane_bending`) are both
    built on it."""
    e0, e1, u, w = xc - xa, xb - xc, xb - xa, xq - xp
    nu = np.linalg.norm(u, axis=1)[:, None]
    e_hat = u / nu
    w_perp = w - np.sum(e_hat * w, axis=1)[:, None] * e_hat
    nw = np.linalg.norm(w_perp, axis=1)[:, None]
    m = w_perp / nw
    return e0, e1, w, nu, e_hat, w_perp, nw, m, s[:, None] * m, np.cross(e0, e1)


def turning_angle(xa, xc, xb, xp, xq, s):
    """φ of every hinge (module docstring), arrays (n, 3) of positions, s (n,)."""
    e0, e1, *_, b, K = hinge_frame(xa, xc, xb, xp, xq, s)
    return np.arctan2(np.sum(K * b, axis=1), np.sum(e0 * e1, axis=1))


def turning_angle_gradient(xa, xc, xb, xp, xq, s):
    """(φ, ∂φ/∂x_a, ∂φ/∂x_c, ∂φ/∂x_b, ∂φ/∂x_p, ∂φ/∂x_q), the gradients (n, 3) each, from the
    equations of the module docstring."""
    e0, e1, w, nu, e_hat, w_perp, nw, m, b, K = hinge_frame(xa, xc, xb, xp, xq, s)
    dot = lambda p, q: np.sum(p * q, axis=1)[:, None]   # noqa: E731
    beta, gamma = dot(K, b), dot(e0, e1)
    phi = np.arctan2(beta, gamma)[:, 0]
    r = 1.0 / (beta ** 2 + gamma ** 2)
    A0 = r * (gamma * np.cross(e1, b) - beta * e1)
    A1 = r * (gamma * np.cross(b, e0) - beta * e0)
    K_perp = K - dot(K, m) * m
    g = s[:, None] * K_perp / nw
    Pg = g - dot(e_hat, g) * e_hat
    Au = -r * gamma * (dot(e_hat, w) * Pg + dot(g, e_hat) * w_perp) / nu
    Aw = r * gamma * Pg
    return phi, -A0 - Au, A0 - A1, A1 + Au, -Aw, Aw


@dataclass
class HingeData:
    """A ply's hinges as the kernels take them (this rank's hinges, local node numbers).

    nodes (n, 5) int64 (a, c, b, p, q), entries ≥ n_nodes virtual; sign (n,) = s of the family;
    inv_ell (n,) = 1/ℓ; width (n,) = c = A/ℓ; D (n,) the bending stiffness (N·mm)."""

    nodes: np.ndarray
    sign: np.ndarray
    inv_ell: np.ndarray
    width: np.ndarray
    D: np.ndarray

    @classmethod
    def from_hinges(cls, h: Hinges, D11: float, D22: float) -> "HingeData":
        D = np.where(h.family == WARP, D11, D22).astype(float)
        return cls(np.ascontiguousarray(h.nodes, dtype=np.int64),
                   FAMILY_SIGN[h.family].astype(float), 1.0 / h.ell, h.area / h.ell, D)

    def __len__(self):
        return len(self.sign)


def support_hinges(nodes, n_nodes: int, n_virtual: int) -> np.ndarray:
    """The clamp hinges: those with a virtual node (index n_nodes ≤ i < n_nodes + n_virtual
    among a, c, b), a bool mask (n_hinges,)."""
    abc = np.asarray(nodes)[:, :3]
    return np.any((abc >= n_nodes) & (abc < n_nodes + n_virtual), axis=1)


def bending_step_numpy(x, xv, hd: HingeData, M, kappa):
    """The definition: one step of the hinges at positions x (n, 3) (virtual points xv):
    κ = φ/ℓ, M ← M + D(κ − κ_prev), κ_prev ← κ, and the internal force f (n, 3),
    f_i = Σ_h c_h M_h ∂φ_h/∂x_i (virtual nodes get none). Updates M and kappa in place.
    Returns (f, work increment Σ_h A_h ½(M_old + M_new)(κ − κ_prev))."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    n = len(x)
    P = [positions(x, xv, hd.nodes[:, k]) for k in range(5)]
    phi, *grads = turning_angle_gradient(*P, hd.sign)
    k_new = phi * hd.inv_ell
    M_old = M.copy()
    M += hd.D * (k_new - kappa)
    area = hd.width / hd.inv_ell
    dW = float(np.sum(area * 0.5 * (M_old + M) * (k_new - kappa)))
    kappa[:] = k_new
    f = np.zeros((n + len(xv), 3))
    F = hd.width * M
    for k, grad in zip((0, 1, 2, 3, 4), grads):
        np.add.at(f, hd.nodes[:, k], F[:, None] * grad)
    return f[:n], dW


# --------------------------------------------------------------------------- the fast path

#: atan on [0, tan(3π/8)] as Cephes' atan (S. L. Moshier): the argument reduced to |z| ≤ 0.66
#: (z = a, (a − 1)/(a + 1) around π/4, −1/a around π/2), atan z = z + z·z² P(z²)/Q(z²) with
#: P of degree 4 and Q monic of degree 5, and π/2's low bits added back (ATAN_MOREBITS).
ATAN_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
          -1.228866684490136173410e2, -6.485021904942025371773e1)
ATAN_Q = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
          4.853903996359136964868e2, 1.945506571482613964425e2)
ATAN_MOREBITS = 6.123233995736765886130e-17
TAN_3PI_8 = 2.41421356237309504880


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def arctan2(y, x):
    """atan2(y, x) in (−π, π] (0 for y = x = 0), within 3 ulp of libm's (tests/test_arctan2.py),
    written out (:data:`ATAN_P`) so that it is inlined into the hinge loop: libm's call was
    30 % of :func:`bending_pass` (22 of 72 ns per hinge on the 5 mm P1 hemisphere lattice, one
    core); with this one the pass takes 63 ns per hinge (both in one process, interleaved)."""
    if x == 0.0:
        if y == 0.0:
            return 0.0
        return 0.5 * math.pi if y > 0.0 else -0.5 * math.pi
    t = y / x
    a = abs(t)
    if a > TAN_3PI_8:
        base, z0, more = 0.5 * math.pi, -1.0 / a, ATAN_MOREBITS
    elif a > 0.66:
        base, z0, more = 0.25 * math.pi, (a - 1.0) / (a + 1.0), 0.5 * ATAN_MOREBITS
    else:
        base, z0, more = 0.0, a, 0.0
    z = z0 * z0
    P, Q = ATAN_P, ATAN_Q
    p = (((P[0] * z + P[1]) * z + P[2]) * z + P[3]) * z + P[4]
    q = ((((z + Q[0]) * z + Q[1]) * z + Q[2]) * z + Q[3]) * z + Q[4]
    r = base + (z0 * (z * p / q) + z0 + more)
    if t < 0.0:
        r = -r
    if x < 0.0:
        r = r + math.pi if y >= 0.0 else r - math.pi
    return r

@numba.njit(cache=True, inline="always")
def add_at_node(f, fh, n, i, c, v0, v1, v2):
    """f[i] += c v (a node of the array x, i < n), else fh[i − n] += c v (a halo or virtual
    node: the caller sends the halo part to the owners, the virtual part is dropped)."""
    if i < n:
        f[3 * i] += c * v0
        f[3 * i + 1] += c * v1
        f[3 * i + 2] += c * v2
    else:
        j = 3 * (i - n)
        fh[j] += c * v0
        fh[j + 1] += c * v1
        fh[j + 2] += c * v2


@numba.njit(cache=True, inline="always")
def add_to_node(f, i, c, v0, v1, v2):
    """f[i] += c v for a node i ≥ 0 of the array x (i < n)."""
    k = np.uint64(i) * U3
    f[k] += c * v0
    f[k + U1] += c * v1
    f[k + U2] += c * v2


@numba.njit(cache=True, inline="always")
def local_position(x, i):
    """x[i] for a node i ≥ 0 of the array x (i < n)."""
    k = np.uint64(i) * U3
    return x[k], x[k + U1], x[k + U2]


@numba.njit(cache=True, inline="always")
def node_position(x, xh, n, i):
    """The position of node i: x[i] for i < n, else the halo/virtual point xh[i − n]."""
    if i < n:
        return x[3 * i], x[3 * i + 1], x[3 * i + 2]
    j = 3 * (i - n)
    return xh[j], xh[j + 1], xh[j + 2]


#: The hinge pass goes by blocks of HINGE_BLOCK hinges held in one flat array, quantity r of
#: hinge i at ``block[r * HINGE_BLOCK + i]`` (as material.LAW_BLOCK): the gathers of a block,
#: then its arithmetic in one loop that LLVM vectorises across hinges, then the scatters.
HINGE_BLOCK = 64
HB_E0, HB_E1, HB_W = 0, 3, 6          #: in: e₀, e₁, w
HB_S, HB_INV_ELL, HB_WIDTH, HB_D = 9, 10, 11, 12
HB_M, HB_KAPPA = 13, 14               #: in: M, κ of the step before; out: the new ones
HB_GA, HB_GC, HB_GB, HB_GW = 15, 18, 21, 24   #: out: c M ∂φ/∂x at a, c, b, q (p: −q's)
HB_DW = 27                            #: out: the hinge's work increment
HB_ROWS = 28


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def hinge_block_arithmetic(b, nh):
    """The curvature, moment update and force of :func:`bending_step_numpy` at the first nh
    hinges of block b (layout of :data:`HINGE_BLOCK`), with ê ⊗ ê = u ⊗ u/|u|² (one square
    root per hinge) and K⊥ = K − β b. A hinge with c M = 0 gets no force (its rows are not
    read). A function of its own, not inlined into the pass: inlined, LLVM did not vectorise
    the loop (its accesses to the block were no longer told apart from the pass's others)."""
    nb = HINGE_BLOCK
    for i in range(nh):
        e0x, e0y, e0z = b[HB_E0 * nb + i], b[(HB_E0 + 1) * nb + i], b[(HB_E0 + 2) * nb + i]
        e1x, e1y, e1z = b[HB_E1 * nb + i], b[(HB_E1 + 1) * nb + i], b[(HB_E1 + 2) * nb + i]
        wx, wy, wz = b[HB_W * nb + i], b[(HB_W + 1) * nb + i], b[(HB_W + 2) * nb + i]
        ux, uy, uz = e0x + e1x, e0y + e1y, e0z + e1z
        iuu = 1.0 / (ux * ux + uy * uy + uz * uz)
        uw = ux * wx + uy * wy + uz * wz                              # |u| (ê·w)
        cw = uw * iuu
        vx, vy, vz = wx - cw * ux, wy - cw * uy, wz - cw * uz          # w⊥
        inw = 1.0 / math.sqrt(vx * vx + vy * vy + vz * vz)
        sb = b[HB_S * nb + i] * inw
        bx, by, bz = sb * vx, sb * vy, sb * vz                        # b = s w⊥/|w⊥|
        Kx = e0y * e1z - e0z * e1y
        Ky = e0z * e1x - e0x * e1z
        Kz = e0x * e1y - e0y * e1x
        beta = Kx * bx + Ky * by + Kz * bz
        gamma = e0x * e1x + e0y * e1y + e0z * e1z
        phi = arctan2(beta, gamma)
        inv_ell = b[HB_INV_ELL * nb + i]
        width = b[HB_WIDTH * nb + i]
        k_old = b[HB_KAPPA * nb + i]
        m_old = b[HB_M * nb + i]
        k_new = phi * inv_ell
        m_new = m_old + b[HB_D * nb + i] * (k_new - k_old)
        b[HB_DW * nb + i] = width / inv_ell * 0.5 * (m_old + m_new) * (k_new - k_old)
        b[HB_M * nb + i] = m_new
        b[HB_KAPPA * nb + i] = k_new
        F = width * m_new
        r = F / (beta * beta + gamma * gamma)                         # c M r
        # A0 = r(γ e1 × b − β e1), A1 = r(γ b × e0 − β e0)
        a0x = r * (gamma * (e1y * bz - e1z * by) - beta * e1x)
        a0y = r * (gamma * (e1z * bx - e1x * bz) - beta * e1y)
        a0z = r * (gamma * (e1x * by - e1y * bx) - beta * e1z)
        a1x = r * (gamma * (by * e0z - bz * e0y) - beta * e0x)
        a1y = r * (gamma * (bz * e0x - bx * e0z) - beta * e0y)
        a1z = r * (gamma * (bx * e0y - by * e0x) - beta * e0z)
        # g = s K⊥/|w⊥| = (s/|w⊥|)(K − (K·b) b) (b = s m̂, s² = 1): K·b = β
        gx, gy, gz = sb * (Kx - beta * bx), sb * (Ky - beta * by), sb * (Kz - beta * bz)
        ug = ux * gx + uy * gy + uz * gz                              # |u| (ê·g)
        cg = ug * iuu
        px, py, pz = gx - cg * ux, gy - cg * uy, gz - cg * uz          # Pg
        # A_u = −rγ [(ê·w) Pg + (g·ê) w⊥]/|u| = −rγ [(u·w) Pg + (u·g) w⊥]/|u|²
        rg = r * gamma
        cu = -rg * iuu
        aux = cu * (uw * px + ug * vx)
        auy = cu * (uw * py + ug * vy)
        auz = cu * (uw * pz + ug * vz)
        b[HB_GA * nb + i] = -a0x - aux
        b[(HB_GA + 1) * nb + i] = -a0y - auy
        b[(HB_GA + 2) * nb + i] = -a0z - auz
        b[HB_GC * nb + i] = a0x - a1x
        b[(HB_GC + 1) * nb + i] = a0y - a1y
        b[(HB_GC + 2) * nb + i] = a0z - a1z
        b[HB_GB * nb + i] = a1x + aux
        b[(HB_GB + 1) * nb + i] = a1y + auy
        b[(HB_GB + 2) * nb + i] = a1z + auz
        b[HB_GW * nb + i] = rg * px
        b[(HB_GW + 1) * nb + i] = rg * py
        b[(HB_GW + 2) * nb + i] = rg * pz


@numba.njit(cache=True, inline="always")
def add_block_force(f, fh, n, real, i, b, r, j):
    """f at node i (:func:`add_at_node`, or plainly when ``real``) += the vector of rows
    r, r + 1, r + 2 at slot j of block b."""
    nb = HINGE_BLOCK
    v0, v1, v2 = b[r * nb + j], b[(r + 1) * nb + j], b[(r + 2) * nb + j]
    if real:
        add_to_node(f, i, 1.0, v0, v1, v2)
    else:
        add_at_node(f, fh, n, i, 1.0, v0, v1, v2)


def hinge_block() -> np.ndarray:
    """The block buffer of :func:`bending_pass` (made once per term)."""
    return np.zeros(HB_ROWS * HINGE_BLOCK)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def bending_pass(x, xh, n, nodes, sign, inv_ell, width, D, M, kappa, f, fh, acc, support, fs,
                 fsh, blk):
    """One pass over the hinges: the curvature, the moment update and the force of
    :func:`bending_step_numpy`, added into f (3 n,) and, for the nodes i ≥ n, into
    fh[3(i − n):]; acc[0] += the work increment. x (3 n,) the positions of the nodes i < n,
    xh the points i ≥ n (virtual clamp nodes, then the halo nodes other ranks own); flat
    arrays. The force of the hinges h with ``support[h]`` (the clamp hinges,
    :func:`support_hinges`) is also added into fs (3 n,) and fsh (as f and fh): the share
    through which the slope clamps act. ``blk``: the block buffer (:func:`hinge_block`, made
    once per term: no allocation in the pass).

    By blocks of :data:`HINGE_BLOCK` hinges: the differences of positions gathered into the
    block, the arithmetic vectorised across the block's hinges
    (:func:`hinge_block_arithmetic`), the forces scattered; a hinge whose five nodes are all
    in x (every hinge on one rank without slope clamps) is read and added without the test
    i < n per node, and with unsigned entries (geometry.U3). On the 5 mm P1 hemisphere lattice
    (7198 hinges, one core, interleaved in one process): 37 against 67 ns per hinge for the
    loop that did each hinge whole (its arithmetic then one hinge at a time, a chain of two
    square roots and six divisions), the force the same to 3e-16 of its largest entry, M and
    κ bit for bit; the unsigned entries then 0.61 of that time (25 against 41 ns), and the
    hinge index unsigned too 0.96 of that, bit for bit."""
    nb = HINGE_BLOCK
    dW = 0.0
    n_h = len(sign)
    for h0 in range(0, n_h, nb):
        nh = min(nb, n_h - h0)
        for j in range(nh):
            h = np.uint64(h0 + j)
            ia, ic, ib, ip, iq = nodes[h, 0], nodes[h, 1], nodes[h, 2], nodes[h, 3], nodes[h, 4]
            if max(max(max(ia, ic), max(ib, ip)), iq) < n:
                xax, xay, xaz = local_position(x, ia)
                xcx, xcy, xcz = local_position(x, ic)
                xbx, xby, xbz = local_position(x, ib)
                xpx, xpy, xpz = local_position(x, ip)
                xqx, xqy, xqz = local_position(x, iq)
            else:
                xax, xay, xaz = node_position(x, xh, n, ia)
                xcx, xcy, xcz = node_position(x, xh, n, ic)
                xbx, xby, xbz = node_position(x, xh, n, ib)
                xpx, xpy, xpz = node_position(x, xh, n, ip)
                xqx, xqy, xqz = node_position(x, xh, n, iq)
            blk[HB_E0 * nb + j] = xcx - xax
            blk[(HB_E0 + 1) * nb + j] = xcy - xay
            blk[(HB_E0 + 2) * nb + j] = xcz - xaz
            blk[HB_E1 * nb + j] = xbx - xcx
            blk[(HB_E1 + 1) * nb + j] = xby - xcy
            blk[(HB_E1 + 2) * nb + j] = xbz - xcz
            blk[HB_W * nb + j] = xqx - xpx
            blk[(HB_W + 1) * nb + j] = xqy - xpy
            blk[(HB_W + 2) * nb + j] = xqz - xpz
            blk[HB_S * nb + j] = sign[h]
            blk[HB_INV_ELL * nb + j] = inv_ell[h]
            blk[HB_WIDTH * nb + j] = width[h]
            blk[HB_D * nb + j] = D[h]
            blk[HB_M * nb + j] = M[h]
            blk[HB_KAPPA * nb + j] = kappa[h]
        hinge_block_arithmetic(blk, nh)
        for j in range(nh):
            h = np.uint64(h0 + j)
            dW += blk[HB_DW * nb + j]
            M[h] = blk[HB_M * nb + j]
            kappa[h] = blk[HB_KAPPA * nb + j]
            if blk[HB_M * nb + j] * blk[HB_WIDTH * nb + j] == 0.0:
                continue
            ia, ic, ib, ip, iq = nodes[h, 0], nodes[h, 1], nodes[h, 2], nodes[h, 3], nodes[h, 4]
            real = max(max(max(ia, ic), max(ib, ip)), iq) < n
            add_block_force(f, fh, n, real, ia, blk, HB_GA, j)
            add_block_force(f, fh, n, real, ic, blk, HB_GC, j)
            add_block_force(f, fh, n, real, ib, blk, HB_GB, j)
            add_block_force(f, fh, n, real, iq, blk, HB_GW, j)
            q = HB_GW * nb + j
            v0, v1, v2 = blk[q], blk[q + nb], blk[q + 2 * nb]
            if real:
                add_to_node(f, ip, -1.0, v0, v1, v2)
            else:
                add_at_node(f, fh, n, ip, -1.0, v0, v1, v2)
            if support[h]:
                add_block_force(fs, fsh, n, False, ia, blk, HB_GA, j)
                add_block_force(fs, fsh, n, False, ic, blk, HB_GC, j)
                add_block_force(fs, fsh, n, False, ib, blk, HB_GB, j)
                add_block_force(fs, fsh, n, False, iq, blk, HB_GW, j)
                add_at_node(fs, fsh, n, ip, -1.0, v0, v1, v2)
    acc[0] += dW


# --------------------------------------------------------------------------- edge moment

@numba.njit(cache=True, error_model="numpy")
def edge_moment_pass(x, xh, n, ends, sign, width, moment, f, fh):
    """The follower edge moment (module docstring) added into f (3 n,) (the nodes i ≥ n into
    fh, as in :func:`bending_pass`): ends (n_e, 4) = (inner, end, p, q), sign (n_e, 2) =
    (s of the family, σ), width (n_e,), moment m (N·mm/mm)."""
    for k in range(len(width)):
        s, sig = sign[k, 0], sign[k, 1]
        xix, xiy, xiz = node_position(x, xh, n, ends[k, 0])
        xjx, xjy, xjz = node_position(x, xh, n, ends[k, 1])
        xpx, xpy, xpz = node_position(x, xh, n, ends[k, 2])
        xqx, xqy, xqz = node_position(x, xh, n, ends[k, 3])
        exx, exy, exz = xjx - xix, xjy - xiy, xjz - xiz
        ne2 = exx * exx + exy * exy + exz * exz
        ne = math.sqrt(ne2)
        tx, ty, tz = sig * exx / ne, sig * exy / ne, sig * exz / ne   # along +a
        wx, wy, wz = xqx - xpx, xqy - xpy, xqz - xpz
        tw = tx * wx + ty * wy + tz * wz
        vx, vy, vz = wx - tw * tx, wy - tw * ty, wz - tw * tz
        nv = math.sqrt(vx * vx + vy * vy + vz * vz)
        c = sig * s / nv                                              # b_out = σ s w⊥/|w⊥|
        bx, by, bz = c * vx, c * vy, c * vz
        F = moment * width[k] / ne2
        fx, fy, fz = F * (by * exz - bz * exy), F * (bz * exx - bx * exz), F * (bx * exy - by * exx)
        add_at_node(f, fh, n, ends[k, 1], 1.0, fx, fy, fz)
        add_at_node(f, fh, n, ends[k, 0], -1.0, fx, fy, fz)


def edge_moment_numpy(x, ends, sign, width, moment):
    """The definition of :func:`edge_moment_pass`: f (n, 3)."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    inner, end, p, q = (ends[:, k] for k in range(4))
    s, sig = sign[:, 0], sign[:, 1]
    e = x[end] - x[inner]
    t = sig[:, None] * e / np.linalg.norm(e, axis=1)[:, None]
    w = x[q] - x[p]
    w_perp = w - np.sum(t * w, axis=1)[:, None] * t
    b_out = (sig * s)[:, None] * w_perp / np.linalg.norm(w_perp, axis=1)[:, None]
    fe = (moment * width / np.sum(e * e, axis=1))[:, None] * np.cross(b_out, e)
    f = np.zeros_like(x)
    np.add.at(f, end, fe)
    np.add.at(f, inner, -fe)
    return f


# --------------------------------------------------------------------------- stable step

def chain_eigenvalue_bound(X, hd: HingeData, mass, n_nodes, fixed=None) -> float:
    """Gershgorin bound of λ_max(m⁻¹K) of the hinges linearised about the reference X (n, 3)
    (module docstring); mass (n,) lumped nodal masses; the rows of the ``fixed`` nodes (a
    mask, the clamped ones) and the virtual nodes are left out. On a uniform lattice it is
    16 (D11/ℓ₁⁴ + D22/ℓ₂⁴)/ρ_A in the interior and 25 % more next to a clamp (the clamp
    hinge's double stiffness), more where the lumped mass of a node is less than its hinges'
    share of area (the corners of a "one_way" lattice)."""
    X = np.asarray(X, dtype=float).reshape(-1, 3)
    if len(hd) == 0:
        return 0.0
    nodes = hd.nodes
    row = np.zeros(max(n_nodes, int(nodes[:, :3].max()) + 1))
    Xa = X[np.minimum(nodes[:, 0], n_nodes - 1)]
    Xc = X[nodes[:, 1]]
    Xb = X[np.minimum(nodes[:, 2], n_nodes - 1)]
    # virtual nodes: the reflected continuation, |E| equal to the real segment's
    L0 = np.where(nodes[:, 0] < n_nodes, np.linalg.norm(Xc - Xa, axis=1),
                  np.linalg.norm(Xb - Xc, axis=1))
    L1 = np.where(nodes[:, 2] < n_nodes, np.linalg.norm(Xb - Xc, axis=1),
                  np.linalg.norm(Xc - Xa, axis=1))
    g = np.stack([1.0 / L0, -1.0 / L0 - 1.0 / L1, 1.0 / L1], axis=1)
    k = hd.width * hd.D * hd.inv_ell
    total = np.abs(g).sum(axis=1)
    for j in range(3):
        np.add.at(row, nodes[:, j], k * np.abs(g[:, j]) * total)
    row = row[:n_nodes] / np.asarray(mass, dtype=float)
    if fixed is not None:
        row[np.asarray(fixed, dtype=bool)] = 0.0
    return float(np.max(row))


# --------------------------------------------------------------------------- the terms

@dataclass
class HaloSpec:
    """The nodes a rank's hinges read but do not own, and where they come from
    (:mod:`fenicsx_drape.model.yarn_layout`): ``send_nodes`` the owned local nodes this rank
    sends, grouped by destination rank (``send_counts[r]`` to rank r); ``recv_slots`` the halo
    slots (index into the halo part of xh) of the nodes it receives, grouped by owner
    (``recv_counts[r]`` from rank r), in the order the owners send them."""

    send_nodes: np.ndarray
    send_counts: np.ndarray
    recv_slots: np.ndarray
    recv_counts: np.ndarray
    n_halo: int

    @classmethod
    def none(cls, size: int = 1) -> "HaloSpec":
        z = np.zeros(0, dtype=np.int64)
        return cls(z, np.zeros(size, np.int64), z, np.zeros(size, np.int64), 0)


def halo_lists_of(halo: HaloSpec, owned, halos, offset: int) -> ExchangeLists:
    """The entries moved between the owners' arrays ``owned`` (a list, each 3 n,) and the
    receiving ranks' ``halos`` (as many; their halo slots after ``offset`` points), as
    :class:`~fenicsx_drape.halo.ExchangeLists`: sent forward they bring the owners' values
    (positions), reverse-added they add the halo values (forces) into the owners'. The solver
    sends them with its ghost updates (term.py: ``halos_forward``, ``halos_reverse``)."""
    send = block_entries(halo.send_nodes, 3)
    recv = block_entries(offset + np.asarray(halo.recv_slots), 3)
    n_send, n_recv = 3 * np.asarray(halo.send_counts), 3 * np.asarray(halo.recv_counts)
    return ExchangeLists(list(owned), [send] * len(owned), [n_send] * len(owned),
                         list(halos), [recv] * len(halos), [n_recv] * len(halos))


class YarnBending(Term):
    """The yarn bending of one P1 ply as a force term (:mod:`fenicsx_drape.physics.term`).

    ``ply`` is anything with the flat positions ``x`` (3 n_local,) (owned nodes first, then
    ghosts; :class:`~fenicsx_drape.model.discretisation.PlyDiscretisation`), ``hinges`` this
    rank's hinges (those whose centre node it owns) with nodes numbered i < n (``n_nodes``, the
    owned nodes: x[i]), n ≤ i < n + n_v (the virtual nodes, ``virtual`` (n_v, 3) their
    reference positions) and n + n_v + j (the halo node j, ``halo``: the nodes other ranks own
    that the hinges read, :class:`HaloSpec`, brought with the positions' ghosts:
    ``halos_forward``);
    ``virtual_clamps`` [(clamp, indices into virtual)] the clamps that move the virtual nodes
    (:meth:`prescribe`, at every :meth:`set_time`). ``eigenvalue_bound``: λ_max of the whole
    ply's hinges (:func:`chain_eigenvalue_bound` on the global lattice); None: from this
    process's hinges (one process).

    Passes: the kernel (:func:`bending_pass`; the solver has brought the halo nodes'
    positions with the positions' ghosts before it, ``halos_forward``, and adds the halo
    nodes' forces into their owners' with the forces' ghosts after the facet passes,
    ``halos_reverse``: one message each way for all plies and terms, not two per term);
    ``force()`` is complete on the owned entries
    (the ghost entries of the array stay 0). State: M and κ per hinge, the positions of the
    virtual and halo nodes, the work Σ A ½(Mₙ + Mₙ₊₁)Δκ (also the "bending" share of the
    internal work in the balance, ``works``). With virtual nodes (slope clamps, on any rank)
    the clamp hinges' share of the force is also ``f_support`` (reverse-added as f), whose
    work is the slope clamps' (``works`` "slope_clamps", ``support_works``; module docstring).
    """

    name = "bending"
    adds_to = INTERNAL

    def __init__(self, ply, hinges: HingeData, virtual=None, virtual_clamps=(), n_nodes=None,
                 halo: HaloSpec | None = None, eigenvalue_bound=None, comm=None):
        self.ply = ply
        self.hinges = hinges
        self.comm = comm
        n = len(ply.x) // 3 if n_nodes is None else int(n_nodes)
        self.n_nodes = n
        self.virtual_reference = (np.zeros((0, 3)) if virtual is None
                                  else np.asarray(virtual, dtype=float).reshape(-1, 3))
        n_v = len(self.virtual_reference)
        self.halo = halo if halo is not None else HaloSpec.none()
        self.xh = np.zeros(3 * (n_v + self.halo.n_halo))
        self.xh[:3 * n_v] = self.virtual_reference.ravel()
        self.virtual_clamps = list(virtual_clamps)
        self.eigenvalue_bound = eigenvalue_bound
        self.f = np.zeros(len(ply.x))
        self.fh = np.zeros_like(self.xh)
        self.support = support_hinges(hinges.nodes, n, n_v)
        self.has_support = bool(self.support.any())
        self.f_support = np.zeros_like(self.f)
        self.fh_support = np.zeros_like(self.xh)
        # the virtual nodes are the whole lattice's on every rank: the same labels everywhere
        self.works = [("bending", self.f)] + ([("slope_clamps", self.f_support)] if n_v else [])
        self.support_works = ("slope_clamps",) if n_v else ()
        self.M = np.zeros(len(hinges))
        self.kappa = np.zeros(len(hinges))
        self.acc = np.zeros(1)
        # the pass's block buffer, in a tuple: scratch, not state (a checkpoint takes the
        # term's arrays)
        self.scratch = (hinge_block(),)
        # in parallel: the halo positions forward, then the halo forces reverse-added, f and
        # (with virtual nodes, which every rank has alike) f_support, in the solver's ghost
        # updates (term.py)
        self.parallel = comm is not None and comm.size > 1
        if self.parallel:
            forces, halo_forces = [self.f], [self.fh]
            if n_v:
                forces.append(self.f_support)
                halo_forces.append(self.fh_support)
            self.halos_forward = (halo_lists_of(self.halo, [ply.x], [self.xh], n_v),)
            self.halos_reverse = (halo_lists_of(self.halo, forces, halo_forces, n_v),)

    @property
    def xv(self) -> np.ndarray:
        """The virtual nodes' current positions (3 n_v,), a view into xh."""
        return self.xh[:3 * len(self.virtual_reference)]

    def prescribe(self, t: float) -> None:
        """Move the virtual nodes with their clamps: x_v = c + M(t)(X_v − c) + s(t) u."""
        xv = self.xv.reshape(-1, 3)
        for clamp, idx in self.virtual_clamps:
            Mt, su = clamp.map_at(t)
            xv[idx] = clamp.center + (self.virtual_reference[idx] - clamp.center) @ Mt.T + su

    def set_time(self, t: float) -> None:
        self.prescribe(t)

    def cell_pass(self) -> None:
        self.f[:] = 0.0
        self.fh[:] = 0.0
        # one process without clamp hinges never writes them (they stay zeros); in parallel
        # the other ranks' clamp hinges add into them
        if self.has_support or self.parallel:
            self.f_support[:] = 0.0
            self.fh_support[:] = 0.0
        h = self.hinges
        bending_pass(self.ply.x, self.xh, self.n_nodes, h.nodes, h.sign, h.inv_ell, h.width,
                     h.D, self.M, self.kappa, self.f, self.fh, self.acc, self.support,
                     self.f_support, self.fh_support, self.scratch[0])

    def force(self) -> np.ndarray:
        return self.f

    def eigenvalue(self, comm, deformed: bool = False, mass=None, fixed=None) -> float:
        """λ_max bound of the hinges at the reference: ``eigenvalue_bound`` when given, else
        :func:`chain_eigenvalue_bound` of this process's hinges (one process)."""
        if self.eigenvalue_bound is not None:
            return float(self.eigenvalue_bound)
        mass = self.ply.mass[0::3] if mass is None else mass
        X = np.asarray(self.ply.X, dtype=float).reshape(-1, 3)[:self.n_nodes]
        lam = chain_eigenvalue_bound(X, self.hinges, mass[:self.n_nodes], self.n_nodes, fixed)
        return comm.allreduce(lam, op=MPI.MAX) if comm is not None else lam

    def stable_time_step(self, comm, deformed: bool = False, mass=None, fixed=None):
        """Δt = 2/√λ of the reference bound (the same when ``deformed``: the hinge stiffness
        c D/ℓ is that of the reference lengths)."""
        lam = self.eigenvalue(comm, deformed, mass, fixed)
        return (2.0 / math.sqrt(lam) if lam > 0.0 else math.inf), "yarn bending (hinge chains)"

    def energy(self) -> float:
        """Σ_h A_h ∫ M dκ over the ply's hinges (= Σ ½ A D κ² for constant D), summed over the
        processes of ``comm``."""
        w = float(self.acc[0])
        return self.comm.allreduce(w, op=MPI.SUM) if self.comm is not None else w

    def state(self) -> dict:
        return {"M": self.M, "kappa": self.kappa, "work": self.acc}

    def cell_average(self, values, cells, complete_ghosts=None) -> np.ndarray:
        """(n_cells, 2) cell means of a per-hinge quantity ``values`` (n_hinges,), e.g.
        :attr:`kappa` or :attr:`M`: column 0 the mean over the warp hinges centred at the
        cell's vertices, column 1 over the weft hinges (a node is the centre of at most one
        hinge of each family; 0 where a cell has none, e.g. at free yarn ends).

        ``cells`` (n_cells, k) local node numbers (owned, then ghost nodes);
        ``complete_ghosts(a)``: returns the (n_local, 4) array ``a`` with its ghost-node rows
        taken from the ranks that own those nodes (in parallel; the hinges of a ghost node are
        its owner's); None on one process."""
        cells = np.asarray(cells, dtype=np.int64)
        n_local = len(self.ply.x) // 3
        centre = self.hinges.nodes[:, 1]
        weft = (self.hinges.sign > 0).astype(np.int64)
        node = np.zeros((n_local, 4))        # (value warp, value weft, has warp, has weft)
        node[centre, weft] = values
        node[centre, 2 + weft] = 1.0
        if complete_ghosts is not None:
            node = complete_ghosts(node)
        total = node[cells].sum(axis=1)      # (n_cells, 4)
        count = total[:, 2:]
        return np.where(count > 0, total[:, :2] / np.maximum(count, 1.0), 0.0)


@dataclass
class MomentEnds:
    """The line ends a follower edge moment acts on, this rank's (those whose end node it
    owns), numbered as the hinges of :class:`YarnBending`: ends (n_e, 4) (inner, end, p, q),
    sign (n_e, 2) (s, σ), width (n_e,) mm; ``offsets`` split them by load (load k:
    ends[offsets[k]:offsets[k + 1]])."""

    ends: np.ndarray
    sign: np.ndarray
    width: np.ndarray
    offsets: np.ndarray


class YarnEdgeMoment(Term):
    """The follower edge moments on the line ends of a P1 ply (module docstring), an external
    force. It reads the positions of the ply's :class:`YarnBending` term (``bending``: its x,
    its virtual and halo points) and sends the forces on halo nodes to their owners with the
    forces' ghosts (``halos_reverse``). ``loads``: one object per load
    with ``value(t)`` (:class:`~fenicsx_drape.physics.loads.EdgeMoment`), in the order of
    ``ends.offsets``; m(t) set by :meth:`set_time` (N·mm/mm)."""

    name = "edge moments"
    adds_to = EXTERNAL
    time_dependent = True

    def __init__(self, bending: YarnBending, ends: MomentEnds, loads=(), comm=None):
        self.bending = bending
        self.ends = np.ascontiguousarray(ends.ends, dtype=np.int64)
        self.sign = np.ascontiguousarray(ends.sign, dtype=float)
        self.width = np.ascontiguousarray(ends.width, dtype=float)
        self.offsets = np.asarray(ends.offsets, dtype=np.int64)
        self.loads = list(loads)
        self.moments = np.zeros(len(self.offsets) - 1)
        self.f = np.zeros_like(bending.f)
        self.fh = np.zeros_like(bending.fh)
        if comm is not None and comm.size > 1:
            self.halos_reverse = (halo_lists_of(bending.halo, [self.f], [self.fh],
                                                len(bending.virtual_reference)),)

    def set_moment(self, m: float) -> None:
        """Every load at the moment m (one process, tests)."""
        self.moments[:] = float(m)

    def set_time(self, t: float) -> None:
        for k, load in enumerate(self.loads):
            self.moments[k] = load.value(t)

    def cell_pass(self) -> None:
        self.f[:] = 0.0
        self.fh[:] = 0.0
        b = self.bending
        for k in range(len(self.moments)):
            a, e = self.offsets[k], self.offsets[k + 1]
            edge_moment_pass(b.ply.x, b.xh, b.n_nodes, self.ends[a:e], self.sign[a:e],
                             self.width[a:e], self.moments[k], self.f, self.fh)

    def force(self) -> np.ndarray:
        return self.f
