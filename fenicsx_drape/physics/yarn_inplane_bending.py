r"""In-plane (geodesic) yarn bending on the fibre-aligned P1 lattice (docs/method.md §4c).

The P1 counterpart of :mod:`fenicsx_drape.physics.inplane_bending` (the second-gradient term
that gives the in-plane instability of a compressed yarn a length, D_g ∂⁴_s on the yarn's
in-plane transverse displacement), on the hinges of :mod:`fenicsx_drape.physics.yarn_bending`:
a hinge is a node c of a warp or weft line with its neighbours a (behind) and b (ahead) and the
cross chord w = x_q − x_p along the other family. With yarn_bending's frame

    e₀ = x_c − x_a,   e₁ = x_b − x_c,   u = x_b − x_a,   ê = u/|u|,
    w⊥ = w − (ê·w) ê,   m̂ = w⊥/|w⊥|,   b = s m̂       (s = −1 warp, +1 weft),

b = t × n is the in-plane normal to the yarn (n = a1 × a2 at the reference) and

    n̂ = b × ê                                           (= n: the ply's normal at the hinge)

completes the orthonormal frame (ê, b, n̂). K = e₀ × e₁ is normal to u, so K = β b + β_g n̂:
its part along b is the yarn's turn out of the surface (yarn_bending's φ) and its part along n̂
the turn within it,

    β_g = K·n̂,   γ = e₀·e₁,   ψ = atan2(β_g, γ),   κ_g = ψ/ℓ,

ℓ = ½(|E₀| + |E₁|) the reference Voronoi length (curvature per reference length, as κ of
yarn_bending; P2's κ_g is per current length: for a yarn stretched by λ the two differ by the
factor λ, the energies by λ²). ψ > 0 when the yarn turns counter-clockwise seen from +n, the sign of the P2
κ_g = (n × e)·p/|e|³. Built from differences, dot and cross products, ψ is invariant under any
rigid motion; for a yarn bent within the plane normal to n̂ (a flat ply) it is the exact angle
between the two segments, so equal chords ℓ of a circle of radius ρ have ψ/ℓ = 2 asin(ℓ/2ρ)/ℓ
(→ 1/ρ, O(ℓ²)), and along a smooth curve ψ/ℓ = κ_g + O(ℓ²). A yarn following a normal section
of the surface (a great circle of a sphere, a ring round a cylinder: K ∥ b) has none.

Energy (conservative, as the P2 term): the hinge stands for the yarn area A_h = c_h ℓ_h
(yarn_bending.HingeData: c the width between the middles of the neighbouring gaps), so

    Π_g = Σ_h A_h ½ D_g κ_h² = Σ_h c_h D_g ψ_h²/(2 ℓ_h),

D_g = in_plane_bending of the hinge's family (N·mm per unit width). Only interior hinges: a free
yarn end carries no in-plane moment, and a clamp does not hold the yarn's in-plane direction
(as the P2 term, which has no facet term on free or clamped edges).

Force, its exact gradient f_i = ∂Π_g/∂x_i = Σ_h c_h D_g (ψ_h/ℓ_h) ∂ψ_h/∂x_i:

    dψ = r(γ dβ_g − β_g dγ),   r = 1/(β_g² + γ²),   dγ = e₁·de₀ + e₀·de₁,
    dβ_g = (e₁ × n̂)·de₀ + (n̂ × e₀)·de₁ + K·dn̂.

The frame turns with u and w: with dn̂ = s(dm̂ × ê + m̂ × dê), ê × K = −β n̂ + β_g b and
K × m̂ = s β_g ê (so the dê term is β_g ê·dê = 0), and m̂·dm̂ = 0,

    K·dn̂ = −s β n̂·dm̂ = H·dw + H_u·du,   H = −s β n̂/|w⊥|,   H_u = −(ê·w) H/|u|

(n̂·dm̂ = n̂·dw⊥/|w⊥|, n̂·dw⊥ = n̂·dw − (ê·w) n̂·du/|u|: the same as K·db of yarn_bending with
the roles of β and β_g exchanged). With B₀ = r(γ e₁ × n̂ − β_g e₁), B₁ = r(γ n̂ × e₀ − β_g e₀),
B_u = rγ H_u, B_w = rγ H:

    ∂ψ/∂x_a = −B₀ − B_u,  ∂ψ/∂x_c = B₀ − B₁,  ∂ψ/∂x_b = B₁ + B_u,  ∂ψ/∂x_q = −∂ψ/∂x_p = B_w.

The NumPy functions below are the definition; :func:`in_plane_bending_pass` (numba) equals them
to round-off (tests/test_yarn_inplane_bending.py).

Stable step. Linearised about the flat state (β = 0: the cross chord drops out) a hinge is a
spring k_h = c_h D_g/ℓ_h on ψ ≈ g_h·y, g = (1/|E₀|, −1/|E₀| − 1/|E₁|, 1/|E₁|) on the in-plane
transverse displacements y of a, c, b: yarn_bending's out-of-plane hinge with D_g for D, whose
Gershgorin bound is :func:`~fenicsx_drape.physics.yarn_bending.chain_eigenvalue_bound`. Unlike
the out-of-plane hinges, the two families act on different dofs: the warp hinges on the
displacements across the warp (along a₂), the weft hinges on those along a₁, orthogonal at the
reference, so K = K_warp ⊕ K_weft and λ_max = max(λ_warp, λ_weft) (:func:`family_eigenvalue_
bound`): 16 max(D_g,warp/ℓ₁⁴, D_g,weft/ℓ₂⁴)/ρ_A inside a uniform lattice, where both
families' rows summed would give their sum. It acts on the membrane's (in-plane) dofs, so it is added to the
membrane's λ (``adds_eigenvalue_to``), Δt = 2/√(λ_membrane + λ_g).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from mpi4py import MPI

from fenicsx_drape.physics.term import INTERNAL, Term
from fenicsx_drape.physics.yarn_bending import (HaloSpec, HingeData, add_at_node, arctan2,
                                                chain_eigenvalue_bound, halo_lists_of,
                                                hinge_frame, node_position, positions)

__all__ = ["in_plane_turning_angle", "in_plane_turning_angle_gradient",
           "in_plane_bending_numpy", "in_plane_bending_pass", "family_eigenvalue_bound",
           "YarnInPlaneBending"]


# --------------------------------------------------------------------------- the definition

def in_plane_turning_angle(xa, xc, xb, xp, xq, s):
    """ψ of every hinge (module docstring), arrays (n, 3) of positions, s (n,)."""
    e0, e1, _, _, e_hat, _, _, _, b, K = hinge_frame(xa, xc, xb, xp, xq, s)
    n_hat = np.cross(b, e_hat)
    return np.arctan2(np.sum(K * n_hat, axis=1), np.sum(e0 * e1, axis=1))


def in_plane_turning_angle_gradient(xa, xc, xb, xp, xq, s):
    """(ψ, ∂ψ/∂x_a, ∂ψ/∂x_c, ∂ψ/∂x_b, ∂ψ/∂x_p, ∂ψ/∂x_q), the gradients (n, 3) each, from the
    equations of the module docstring."""
    e0, e1, w, nu, e_hat, _, nw, _, b, K = hinge_frame(xa, xc, xb, xp, xq, s)
    dot = lambda p, q: np.sum(p * q, axis=1)[:, None]   # noqa: E731
    n_hat = np.cross(b, e_hat)
    beta, beta_g, gamma = dot(K, b), dot(K, n_hat), dot(e0, e1)
    psi = np.arctan2(beta_g, gamma)[:, 0]
    r = 1.0 / (beta_g ** 2 + gamma ** 2)
    B0 = r * (gamma * np.cross(e1, n_hat) - beta_g * e1)
    B1 = r * (gamma * np.cross(n_hat, e0) - beta_g * e0)
    H = -s[:, None] * beta * n_hat / nw
    Bu = -r * gamma * dot(e_hat, w) * H / nu
    Bw = r * gamma * H
    return psi, -B0 - Bu, B0 - B1, B1 + Bu, -Bw, Bw


def in_plane_bending_numpy(x, xh, hd: HingeData):
    """The definition: the force f (n, 3), f_i = Σ_h c_h D_h (ψ_h/ℓ_h) ∂ψ_h/∂x_i, and the
    energy Π_g = Σ_h c_h D_h ψ_h²/(2 ℓ_h) of the hinges ``hd`` (D the in-plane stiffness) at the
    positions x (n, 3), xh (n_h, 3) those of the nodes i ≥ n (none receive a force)."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    xh = np.asarray(xh, dtype=float).reshape(-1, 3)
    n = len(x)
    P = [positions(x, xh, hd.nodes[:, k]) for k in range(5)]
    psi, *grads = in_plane_turning_angle_gradient(*P, hd.sign)
    energy = float(np.sum(0.5 * hd.width * hd.D * psi ** 2 * hd.inv_ell))
    F = hd.width * hd.D * psi * hd.inv_ell
    f = np.zeros((n + len(xh), 3))
    for k, grad in enumerate(grads):
        np.add.at(f, hd.nodes[:, k], F[:, None] * grad)
    return f[:n], energy


# --------------------------------------------------------------------------- the fast path

@numba.njit(cache=True, error_model="numpy", fastmath=True)
def in_plane_bending_pass(x, xh, n, nodes, sign, inv_ell, width, D, f, fh):
    """One pass over the hinges: the force of :func:`in_plane_bending_numpy` added into f
    (3 n,) and, for the nodes i ≥ n (halo nodes other ranks own), into fh[3(i − n):]; x (3 n,)
    the positions of the nodes i < n, xh those of the nodes i ≥ n; flat arrays, no allocation.
    Returns the energy Σ_h c_h D_h ψ_h²/(2 ℓ_h) of the hinges."""
    energy = 0.0
    for h in range(len(sign)):
        xax, xay, xaz = node_position(x, xh, n, nodes[h, 0])
        xcx, xcy, xcz = node_position(x, xh, n, nodes[h, 1])
        xbx, xby, xbz = node_position(x, xh, n, nodes[h, 2])
        xpx, xpy, xpz = node_position(x, xh, n, nodes[h, 3])
        xqx, xqy, xqz = node_position(x, xh, n, nodes[h, 4])
        e0x, e0y, e0z = xcx - xax, xcy - xay, xcz - xaz
        e1x, e1y, e1z = xbx - xcx, xby - xcy, xbz - xcz
        ux, uy, uz = e0x + e1x, e0y + e1y, e0z + e1z
        wx, wy, wz = xqx - xpx, xqy - xpy, xqz - xpz
        nu = math.sqrt(ux * ux + uy * uy + uz * uz)
        ex, ey, ez = ux / nu, uy / nu, uz / nu
        ew = ex * wx + ey * wy + ez * wz
        vx, vy, vz = wx - ew * ex, wy - ew * ey, wz - ew * ez          # w⊥
        nw = math.sqrt(vx * vx + vy * vy + vz * vz)
        s = sign[h]
        bx, by, bz = s * vx / nw, s * vy / nw, s * vz / nw
        # n̂ = b × ê
        nx = by * ez - bz * ey
        ny = bz * ex - bx * ez
        nz = bx * ey - by * ex
        Kx = e0y * e1z - e0z * e1y
        Ky = e0z * e1x - e0x * e1z
        Kz = e0x * e1y - e0y * e1x
        beta = Kx * bx + Ky * by + Kz * bz
        beta_g = Kx * nx + Ky * ny + Kz * nz
        gamma = e0x * e1x + e0y * e1y + e0z * e1z
        psi = arctan2(beta_g, gamma)
        c = width[h] * D[h] * inv_ell[h]
        energy += 0.5 * c * psi * psi
        F = c * psi
        if F == 0.0:
            continue
        r = 1.0 / (beta_g * beta_g + gamma * gamma)
        # B0 = r(γ e1 × n̂ − β_g e1), B1 = r(γ n̂ × e0 − β_g e0)
        b0x = r * (gamma * (e1y * nz - e1z * ny) - beta_g * e1x)
        b0y = r * (gamma * (e1z * nx - e1x * nz) - beta_g * e1y)
        b0z = r * (gamma * (e1x * ny - e1y * nx) - beta_g * e1z)
        b1x = r * (gamma * (ny * e0z - nz * e0y) - beta_g * e0x)
        b1y = r * (gamma * (nz * e0x - nx * e0z) - beta_g * e0y)
        b1z = r * (gamma * (nx * e0y - ny * e0x) - beta_g * e0z)
        # B_w = rγ H, H = −s β n̂/|w⊥|; B_u = −(ê·w) B_w/|u|
        cw = -r * gamma * s * beta / nw
        bwx, bwy, bwz = cw * nx, cw * ny, cw * nz
        cu = -ew / nu
        bux, buy, buz = cu * bwx, cu * bwy, cu * bwz
        add_at_node(f, fh, n, nodes[h, 0], F, -b0x - bux, -b0y - buy, -b0z - buz)
        add_at_node(f, fh, n, nodes[h, 1], F, b0x - b1x, b0y - b1y, b0z - b1z)
        add_at_node(f, fh, n, nodes[h, 2], F, b1x + bux, b1y + buy, b1z + buz)
        add_at_node(f, fh, n, nodes[h, 3], F, -bwx, -bwy, -bwz)
        add_at_node(f, fh, n, nodes[h, 4], F, bwx, bwy, bwz)
    return energy


# --------------------------------------------------------------------------- stable step

def family_eigenvalue_bound(X, hd: HingeData, mass, n_nodes, fixed=None) -> float:
    """λ_max bound of the hinges ``hd`` linearised about the flat reference X (n, 3): the larger
    of the two families' Gershgorin bounds (chain_eigenvalue_bound of each family's hinges
    alone; they act on orthogonal in-plane dofs, module docstring). mass (n,) lumped nodal
    masses; ``fixed`` a mask of the nodes left out (the clamped ones)."""
    lam = 0.0
    for s in np.unique(hd.sign):
        k = hd.sign == s
        family = HingeData(hd.nodes[k], hd.sign[k], hd.inv_ell[k], hd.width[k], hd.D[k])
        lam = max(lam, chain_eigenvalue_bound(X, family, mass, n_nodes, fixed))
    return lam


# --------------------------------------------------------------------------- the term

class YarnInPlaneBending(Term):
    """The in-plane yarn bending of one P1 ply as a force term (:mod:`fenicsx_drape.physics.
    term`), f = ∂Π_g/∂x (module docstring).

    ``ply``: anything with the flat positions ``x`` (3 n_local,) (owned nodes first), ``mass``
    and ``X`` (:class:`~fenicsx_drape.model.discretisation.PlyDiscretisation`); ``hinges`` this
    rank's interior hinges (those whose centre node it owns, D the in-plane stiffness D_g of
    their family), numbered i < n (``n_nodes``, the owned nodes) and n + j (the halo node j:
    the nodes other ranks own that the hinges read,
    :class:`~fenicsx_drape.physics.yarn_bending.HaloSpec`, brought with the solver's ghost
    updates: ``halos_forward``). ``eigenvalue_bound``: λ_max of the
    whole ply's hinges (:func:`family_eigenvalue_bound` on the global lattice); None: from this
    process's hinges (one process). ``membrane``: the ply's membrane term, whose stable step
    this term's λ adds to (it acts on the same dofs).

    Passes: the kernel (:func:`in_plane_bending_pass`), the halo positions brought before it
    and the halo nodes' forces added into their owners' after the facet passes by the
    solver's ghost updates (``halos_forward``, ``halos_reverse``); ``force()`` is then
    complete on the owned entries.
    No state: ``energy()`` is Π_g at the last pass, summed over processes; its work is part of
    the internal work the membrane reports (as the P2 in-plane term's)."""

    name = "in-plane bending"
    adds_to = INTERNAL
    adds_eigenvalue_to = "membrane"

    def __init__(self, ply, hinges: HingeData, n_nodes=None, halo: HaloSpec | None = None,
                 eigenvalue_bound=None, comm=None, membrane=None):
        self.ply = ply
        self.hinges = hinges
        self.comm = comm
        self.n_nodes = len(ply.x) // 3 if n_nodes is None else int(n_nodes)
        self.halo = halo if halo is not None else HaloSpec.none()
        self.xh = np.zeros(3 * self.halo.n_halo)
        self.f = np.zeros(len(ply.x))
        self.fh = np.zeros_like(self.xh)
        self.eigenvalue_bound = eigenvalue_bound
        self.local_energy = 0.0
        if comm is not None and comm.size > 1:        # sent with the solver's ghost updates
            self.halos_forward = (halo_lists_of(self.halo, [ply.x], [self.xh], 0),)
            self.halos_reverse = (halo_lists_of(self.halo, [self.f], [self.fh], 0),)
        if membrane is not None:
            membrane.same_dofs.append(self)

    def cell_pass(self) -> None:
        self.f[:] = 0.0
        self.fh[:] = 0.0
        h = self.hinges
        self.local_energy = in_plane_bending_pass(self.ply.x, self.xh, self.n_nodes, h.nodes,
                                                  h.sign, h.inv_ell, h.width, h.D, self.f,
                                                  self.fh)

    def force(self) -> np.ndarray:
        return self.f

    def eigenvalue(self, comm, deformed: bool = False) -> float:
        """λ_max bound of the hinges at the reference (module docstring): ``eigenvalue_bound``
        when given, else :func:`family_eigenvalue_bound` of this process's hinges (one process,
        free nodes); the same when ``deformed`` (the spring c D_g/ℓ is of the reference
        lengths)."""
        if self.eigenvalue_bound is not None:
            return float(self.eigenvalue_bound)
        n = self.n_nodes
        X = np.asarray(self.ply.X, dtype=float).reshape(-1, 3)[:n]
        lam = family_eigenvalue_bound(X, self.hinges, self.ply.mass[0::3][:n], n)
        return comm.allreduce(lam, op=MPI.MAX) if comm is not None else lam

    def energy(self) -> float:
        """Π_g at the last pass, summed over the processes of ``comm``."""
        e = float(self.local_energy)
        return self.comm.allreduce(e, op=MPI.SUM) if self.comm is not None else e
