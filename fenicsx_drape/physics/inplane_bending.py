r"""In-plane (geodesic) bending of the yarns: the second-gradient term that gives the in-plane
instability of a compressed yarn a length (docs/verification.md, Wrinkles).

Why. A yarn carrying N turns in its plane against C12 + N (tests/test_stability.py): compressed
beyond the shear stiffness (N < −C12, 0.09 % for G1151 at C11 = 100 N/mm) the first-gradient
membrane has no in-plane stability at all, and since nothing in it has a length, the band that
forms is one cell wide and the finest lattice fails first. A yarn also resists being bent in
its plane (a tow is a few mm wide: the "in-plane bending" or second-gradient stiffness of
woven fabrics, Ferretti, Madeo, dell'Isola & Boisse 2014; Boisse et al. 2017). With it, a
sinusoidal in-plane mode of wavenumber k costs (C12 + N) k² + D_g k⁴ per unit amplitude², so
the compressed yarn is stable down to N = −C12 − D_g k² and the band has the width
ℓ ~ √(D_g / |C12 + N|), fixed by the material, not by the lattice.

Kinematics, on the flat reference mesh with the P2 position x(X) (as :mod:`bending`): for the
yarn of reference direction A (unit 2-vector: warp a₁⁰ or weft a₂⁰)

    e = F A = A₁ x,1 + A₂ x,2          (current yarn tangent, stretch |e|)
    p = x,αβ A_α A_β                     (second derivative along the yarn, constant per cell)
    n = x,1 × x,2 / |x,1 × x,2|          (surface normal)
    κ_g = (n × e)·p / |e|³               (geodesic curvature: the yarn's curvature in the
                                          tangent plane, per current length)

κ_g leaves out the normal curvature n·p/|e|² (that is the out-of-plane bending of
:mod:`bending`): a yarn draped over the punch along a great circle has κ_g = 0. Linearised
about the flat ply (x = X + u), κ_g = ∂²w/∂s², w = b·u, b = e_z × A (the yarn's in-plane
transverse displacement), s along A.

Kink of the yarn across an interior facet (x is C0, so x,ν jumps): with e±, n± the two sides'

    ē = ½(e⁺ + e⁻),  n̄ = n⁺ + n⁻,  d = e⁺ − e⁻,  θ_g = (n̄ × ē)·d / (|n̄| |ē|²),

the in-plane turn of the yarn's tangent across the edge (to first order; swapping the sides
flips d and ν together, so every term below is independent of which side dolfinx calls '+',
and all are built of dots and crosses of current vectors: objective). Linearised,
θ_g = (∇w⁺ − ∇w⁻)·A = [[∂w/∂ν]] (A·ν⁺).

Energy (symmetric C0 interior penalty, Brenner, for the directional operator D_g ∂⁴_s; the
moment M_g = D_g κ_g, whose normal component on an edge is M_g (A·ν)², and [[∂w/∂ν]] =
θ_g/(A·ν)):

    Π_g = Σ_yarns D_g [ ∫_T ½ κ_g² dA₀
                       + Σ_F ∫_F ( −{κ_g} (A·ν) θ_g + (α/2h_F) (A·ν)² θ_g² ) ds₀ ],

{κ_g} the mean of both sides' κ_g at the facet point, α the bending penalty factor (8), h_F the
edge length, D_g = D_g,warp or D_g,weft (N·mm, per unit width, as D11/D22). The internal force
is f = ∂Π_g/∂x (UFL: ``ufl.derivative``): conservative, symmetric, zero under any rigid motion.
Free and clamped edges get no facet term (the clamp does not hold the yarn's in-plane
direction). Quadrature: the cell term on the degree-2 rule of the plies, the facets on the
degree-2 interval rule (the rules of :mod:`bending`, so the two paths agree to
round-off).

The fast path :class:`NumbaInPlaneBending` (cell loop over the owned cells, facet loop over the
owned interior facets, as :mod:`bending`) differentiates Π_g by hand with

    δκ_g = g·δn + b·δe + c·δp,   g = (e × p)/|e|³,   b = (p × n)/|e|³ − 3 κ_g e/|e|²,
           c = (n × e)/|e|³,     δe = A₁ δx,1 + A₂ δx,2,   δp = Σ_i v_i (A⊗A : ∇∇φ_i),
    δθ_g = G_n·(δn⁺ + δn⁻) + (½ G_e + G_d)·δe⁺ + (½ G_e − G_d)·δe⁻,
           G_n = (ē × d)/(|n̄||ē|²) − θ_g n̄/|n̄|²,   G_e = (d × n̄)/(|n̄||ē|²) − 2 θ_g ē/|ē|²,
           G_d = (n̄ × ē)/(|n̄||ē|²),

and δn through h = (g − (g·n) n)/|c| (bending's module docstring); tests check it
against dolfinx's assembly of ``ufl.derivative(Π_g)`` to 1e-11 (tests/test_inplane_bending.py).
On a ply that also has out-of-plane bending the solver runs neither loop: the cell term rides in
the material pass (membrane.shell_forces) and the facet terms in the bending facet loop
(:func:`bending_and_in_plane_facet_forces`, the sides' tangents, normals and scatter shared).

Stable step: the operator is D_g ∂⁴_s on the in-plane dofs, measured (IN_PLANE_LAMBDA_MAX_H4) at
0.5 of the out-of-plane bending operator of the same D (bending.LAMBDA_MAX_H4);
it adds to the membrane's λ on the same dofs: λ ≤ λ_membrane + IN_PLANE_LAMBDA_MAX_H4 (α/8)
D_g/(ρ_A ℓ⁴) (:func:`eigenvalue_bound`; tests check it against the assembled operator).
"""

from __future__ import annotations

import numba
import numpy as np
import ufl
from dolfinx import fem

from fenicsx_drape import compat
from fenicsx_drape.model.discretisation import (PlyDiscretisation, reference_second_derivatives,
                                                shortest_edge)
from fenicsx_drape.physics.bending import (BendingFacets, bending_step_factor, cell_normal,
                                           kink_force_terms, normal_moment, point_kink_angle)
from fenicsx_drape.physics.geometry import (cross, dot, node_positions, projected_second_derivative,
                                            side_frame)
from fenicsx_drape.physics.term import INTERNAL, Term, assemble_into

#: λ_max ℓ⁴ ρ_A / D_g of the in-plane bending operator (dense tangent by central differences of
#: the force at the flat ply, free edges, HRZ mass, α = 8, the same D_g for both yarns, ℓ the
#: shortest cell edge): 0° lattice 1.84e3 (one-way diagonals) / 2.19e3 (centre), 45° lattice
#: 2.28e3, 30° cut lattice 1.0e3, unstructured gmsh 1.37e3 (tests/test_inplane_bending.py);
#: the largest with 20 % margin, 0.6 of the out-of-plane bending.LAMBDA_MAX_H4.
IN_PLANE_LAMBDA_MAX_H4 = 2.75e3

#: the empty tables that mean 'no out-of-plane bending term' to the loops below
NO_PD2 = np.zeros((0, 0))
NO_MQ = np.zeros((0, 3), dtype=np.int64)
NO_MW = np.zeros((0, 3))
NO_M = np.zeros((0, 3))
#: the yarn tables (A, D_g) that mean 'no in-plane yarn cell term' to membrane.shell_forces
NO_YARNS = (np.zeros((0, 2)), np.zeros(0))

__all__ = ["yarn_tangent", "yarn_second_derivative", "geodesic_curvature", "yarn_kink_angle",
           "in_plane_bending_energy", "UFLInPlaneBending", "NumbaInPlaneBending",
           "eigenvalue_bound", "yarn_projected_second_derivatives"]


# --- the definition (UFL) -----------------------------------------------------------------------

def yarn_tangent(x, A):
    """e = F A (UFL 3-vector), A the reference yarn direction (2 numbers)."""
    return ufl.dot(ufl.grad(x), ufl.as_vector([float(A[0]), float(A[1])]))


def yarn_second_derivative(x, A):
    """p = x,αβ A_α A_β (UFL 3-vector)."""
    Av = ufl.as_vector([float(A[0]), float(A[1])])
    return ufl.dot(ufl.dot(ufl.grad(ufl.grad(x)), Av), Av)


def geodesic_curvature(x, A):
    """κ_g = (n × e)·p / |e|³ (UFL scalar, per current length)."""
    e = yarn_tangent(x, A)
    p = yarn_second_derivative(x, A)
    n = cell_normal(x)
    ee = ufl.dot(e, e)
    return ufl.dot(ufl.cross(n, e), p) / (ee * ufl.sqrt(ee))


def yarn_kink_angle(x, A):
    """θ_g = (n̄ × ē)·d / (|n̄| |ē|²) on interior facets (restricted expression, use in dS)."""
    e = yarn_tangent(x, A)
    n = cell_normal(x)
    eb = 0.5 * (e("+") + e("-"))
    nb = n("+") + n("-")
    d = e("+") - e("-")
    return ufl.dot(ufl.cross(nb, eb), d) / (ufl.sqrt(ufl.dot(nb, nb)) * ufl.dot(eb, eb))


def in_plane_bending_energy(x, yarns, alpha=8.0, degree=2, facet_degree=2):
    """Π_g (module docstring) as a UFL functional; ``yarns``: [(A, D_g), …] with D_g > 0."""
    msh = x.function_space.mesh
    dx = ufl.dx(domain=msh, metadata={"quadrature_degree": degree, "quadrature_rule": "default"})
    dS = ufl.dS(domain=msh, metadata={"quadrature_degree": facet_degree})
    nu = ufl.FacetNormal(msh)("+")
    h = ufl.FacetArea(msh)("+")
    energy = 0
    for A, Dg in yarns:
        kg = geodesic_curvature(x, A)
        th = yarn_kink_angle(x, A)
        an = float(A[0]) * nu[0] + float(A[1]) * nu[1]
        energy += float(Dg) * 0.5 * kg ** 2 * dx
        energy += float(Dg) * (-0.5 * (kg("+") + kg("-")) * an * th
                               + 0.5 * alpha / h * an ** 2 * th ** 2) * dS
    return energy


def ply_yarns(ply: PlyDiscretisation):
    """[(A, D_g)] of the ply's yarns with in-plane bending stiffness (warp, weft)."""
    law = ply.law
    out = []
    if law.in_plane_bending_warp > 0.0:
        out.append((np.asarray(ply.a1, dtype=float), law.in_plane_bending_warp))
    if law.in_plane_bending_weft > 0.0:
        out.append((np.asarray(ply.a2, dtype=float), law.in_plane_bending_weft))
    return out


def _p2_ply(ply: PlyDiscretisation) -> PlyDiscretisation:
    """The ply, if it is P2 (κ_g needs the second derivatives of x); else a ValueError."""
    if ply.degree != 2:
        raise ValueError(f"ply '{ply.name}': in-plane bending needs element degree 2")
    return ply


class UFLInPlaneBending:
    """f = ∂Π_g/∂x assembled by dolfinx from ``ufl.derivative`` of :func:`in_plane_bending_energy`
    (the definition; ``solver.bending_assembly = "ufl"``). ``energy()``: Π_g, summed over ranks."""

    def __init__(self, ply: PlyDiscretisation, alpha=8.0, facet_degree=2):
        self.ply, self.alpha = _p2_ply(ply), float(alpha)
        x = ply.x_fn
        self.Pi = in_plane_bending_energy(x, ply_yarns(ply), self.alpha, 2, facet_degree)
        v = ufl.TestFunction(ply.V)
        self.form = fem.form(ufl.derivative(self.Pi, x, v))
        self.energy_form = fem.form(self.Pi)
        self.f_g = fem.Function(ply.V, name="in_plane_bending_force")

    def force(self) -> np.ndarray:
        """The force (owned entries summed over processes); the array."""
        return assemble_into(self.f_g, self.form)

    def energy(self) -> float:
        return float(self.ply.msh.comm.allreduce(fem.assemble_scalar(self.energy_form)))


# --- the fast path (numba) ---------------------------------------------------------------------

def yarn_projected_second_derivatives(d2, yarns) -> np.ndarray:
    """A⊗A : ∇∇φ_i = A₁² φ,11 + A₂² φ,22 + 2 A₁A₂ φ,12 per cell, node and yarn:
    (n_cells, n_dofs, n_yarns) from d2 (n_cells, n_dofs, 3) = (φ,11, φ,22, φ,12)."""
    out = np.zeros(d2.shape[:2] + (len(yarns),))
    for k, (A, _) in enumerate(yarns):
        out[..., k] = A[0] ** 2 * d2[..., 0] + A[1] ** 2 * d2[..., 1] + 2.0 * A[0] * A[1] * d2[..., 2]
    return np.ascontiguousarray(out)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def yarn_terms(n, a1, a2, A0, A1, p):
    """e = A₀ a₁ + A₁ a₂, κ_g and the coefficients g, b, c of δκ_g = g·δn + b·δe + c·δp
    (module docstring) at a point with normal n."""
    e = (A0 * a1[0] + A1 * a2[0], A0 * a1[1] + A1 * a2[1], A0 * a1[2] + A1 * a2[2])
    ie2 = 1.0 / dot(e, e)
    ie3 = ie2 * np.sqrt(ie2)
    nxe = cross(n, e)
    kap = dot(nxe, p) * ie3
    exp_ = cross(e, p)
    pxn = cross(p, n)
    gk = (exp_[0] * ie3, exp_[1] * ie3, exp_[2] * ie3)
    bk = (pxn[0] * ie3 - 3.0 * kap * e[0] * ie2, pxn[1] * ie3 - 3.0 * kap * e[1] * ie2,
          pxn[2] * ie3 - 3.0 * kap * e[2] * ie2)
    ck = (nxe[0] * ie3, nxe[1] * ie3, nxe[2] * ie3)
    return e, kap, gk, bk, ck


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _yarn_second_derivatives(xs, r, pA):
    """p_k = Σ_i x_i (A_k⊗A_k : ∇∇φ_i) of side/cell row r for yarns k = 0, 1 (the second is
    zero when the ply has one yarn with in-plane bending); xs = node_positions of row r."""
    p0 = p1 = p2 = q0 = q1 = q2 = 0.0
    two = pA.shape[2] > 1
    for i in range(6):
        x0, x1, x2 = xs[i]
        w = pA[r, i, 0]
        p0 += x0 * w
        p1 += x1 * w
        p2 += x2 * w
        if two:
            w = pA[r, i, 1]
            q0 += x0 * w
            q1 += x1 * w
            q2 += x2 * w
    return (p0, p1, p2), (q0, q1, q2)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _add_variation(f, dofs, r, grad, g, pd2, B, pA, a1, a2, n, inv_c, gn_, b1, b2, c0, c1):
    """f_i += ∂/∂v_i of ĝ·δn + b₁·δa₁ + b₂·δa₂ + B n·δ(P:∇∇x) + c₀·δp₀ + c₁·δp₁ at a point of
    row r: (a₂ × h + b₁) φ_i,1 + (h × a₁ + b₂) φ_i,2 + B (P:∇∇φ_i) n + c₀ (A₀⊗A₀:∇∇φ_i)
    + c₁ (A₁⊗A₁:∇∇φ_i), h = (ĝ − (ĝ·n)n)/|c| (the yarns' and the out-of-plane bending's terms
    summed: one pass over the nodes). pd2 (rows, 6) P:∇∇φ_i, or an empty (0, 0) array: no
    out-of-plane term (B unused)."""
    gn = dot(gn_, n)
    h = ((gn_[0] - gn * n[0]) * inv_c, (gn_[1] - gn * n[1]) * inv_c, (gn_[2] - gn * n[2]) * inv_c)
    r1 = cross(a2, h)
    r2 = cross(h, a1)
    r10, r11, r12 = r1[0] + b1[0], r1[1] + b1[1], r1[2] + b1[2]
    r20, r21, r22 = r2[0] + b2[0], r2[1] + b2[1], r2[2] + b2[2]
    two = pA.shape[2] > 1
    bend = pd2.shape[0] > 0
    n0, n1, n2 = B * n[0], B * n[1], B * n[2]
    for i in range(dofs.shape[1]):
        d = 3 * dofs[r, i]
        gx = grad[g, i, 0]
        gy = grad[g, i, 1]
        p = pA[r, i, 0]
        f0 = r10 * gx + r20 * gy + c0[0] * p
        f1 = r11 * gx + r21 * gy + c0[1] * p
        f2 = r12 * gx + r22 * gy + c0[2] * p
        if two:
            q = pA[r, i, 1]
            f0 += c1[0] * q
            f1 += c1[1] * q
            f2 += c1[2] * q
        if bend:
            q = pd2[r, i]
            f0 += n0 * q
            f1 += n1 * q
            f2 += n2 * q
        f[d] += f0
        f[d + 1] += f1
        f[d + 2] += f2


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _axpy(s, a, y):
    """y + s a for 3-tuples."""
    return (y[0] + s * a[0], y[1] + s * a[1], y[2] + s * a[2])


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def in_plane_cell_forces(x, cell_dofs, grad, pA, wdet, yarnA, yarnD, f):
    """Cell term f_i += Σ_q w_q|J| Σ_k D_g,k κ_g,k ∂κ_g,k/∂v_i over the given cells, yarns
    k < yarnA.shape[0] ≤ 2 (A = yarnA[k], D_g = yarnD[k]); grad (n_cells n_q, 6, 2) ∇φ_i at
    point row c n_q + q; pA (n_cells, 6, n_yarns); wdet (n_cells, n_q). Returns Π_g's cell part.
    """
    n_cells, n_q = wdet.shape[0], wdet.shape[1]
    ny = yarnA.shape[0]
    zero = (0.0, 0.0, 0.0)
    energy = 0.0
    for c in range(n_cells):
        xs = node_positions(x, cell_dofs, c)
        p_0, p_1 = _yarn_second_derivatives(xs, c, pA)
        for q in range(n_q):
            g = c * n_q + q
            a1, a2, n, inv_c = side_frame(xs, grad, g)
            gn = b1 = b2 = c0 = c1 = zero
            for k in range(ny):
                A0, A1 = yarnA[k, 0], yarnA[k, 1]
                e, kap, gk, bk, ck = yarn_terms(n, a1, a2, A0, A1, p_0 if k == 0 else p_1)
                s = wdet[c, q] * yarnD[k] * kap
                energy += 0.5 * s * kap
                gn = _axpy(s, gk, gn)
                b1 = _axpy(s * A0, bk, b1)
                b2 = _axpy(s * A1, bk, b2)
                if k == 0:
                    c0 = (s * ck[0], s * ck[1], s * ck[2])
                else:
                    c1 = (s * ck[0], s * ck[1], s * ck[2])
            _add_variation(f, cell_dofs, c, grad, g, NO_PD2, 0.0, pA, a1, a2, n, inv_c, gn, b1,
                           b2, c0, c1)
    return energy


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def yarn_facet_terms(npl, nmi, a1p, a2p, a1m, a2m, pp, pm, nu0, nu1, ih, w, yarnA, yarnD, alpha):
    """The facet terms of the yarns at one interior facet point (weight w, 1/h_F = ih, ν out of
    '+'; pp, pm = the sides' (p₀, p₁)): Π_g's facet part there and the coefficients of its
    variation on each side, (energy, ĝ⁺, ĝ⁻, b₁⁺, b₂⁺, b₁⁻, b₂⁻, c₀⁺, c₁⁺, c₀⁻, c₁⁻), as
    :func:`_add_variation` takes them (module docstring: δθ_g through G_n, G_e, G_d)."""
    zero = (0.0, 0.0, 0.0)
    nb = (npl[0] + nmi[0], npl[1] + nmi[1], npl[2] + nmi[2])
    inb2 = 1.0 / dot(nb, nb)
    inb = np.sqrt(inb2)
    gnp = gnm = b1p = b2p = b1m = b2m = c0p = c1p = c0m = c1m = zero
    energy = 0.0
    for k in range(yarnA.shape[0]):
        A0, A1 = yarnA[k, 0], yarnA[k, 1]
        an = A0 * nu0 + A1 * nu1
        ep, kp, gkp, bkp, ckp = yarn_terms(npl, a1p, a2p, A0, A1, pp[0] if k == 0 else pp[1])
        em, km, gkm, bkm, ckm = yarn_terms(nmi, a1m, a2m, A0, A1, pm[0] if k == 0 else pm[1])
        eb = (0.5 * (ep[0] + em[0]), 0.5 * (ep[1] + em[1]), 0.5 * (ep[2] + em[2]))
        dv = (ep[0] - em[0], ep[1] - em[1], ep[2] - em[2])
        ieb2 = 1.0 / dot(eb, eb)
        sc = inb * ieb2
        m = cross(nb, eb)
        th = dot(m, dv) * sc
        exd = cross(eb, dv)
        dxn = cross(dv, nb)
        Gn = (exd[0] * sc - th * nb[0] * inb2, exd[1] * sc - th * nb[1] * inb2,
              exd[2] * sc - th * nb[2] * inb2)
        Ge = (dxn[0] * sc - 2.0 * th * eb[0] * ieb2, dxn[1] * sc - 2.0 * th * eb[1] * ieb2,
              dxn[2] * sc - 2.0 * th * eb[2] * ieb2)
        Gd = (m[0] * sc, m[1] * sc, m[2] * sc)
        wD = w * yarnD[k]
        energy += wD * (-0.5 * (kp + km) * an * th + 0.5 * alpha * ih * an * an * th * th)
        St = wD * (-0.5 * an * (kp + km) + alpha * ih * an * an * th)
        Sk = -0.5 * wD * an * th
        # δn⁺, δn⁻: St G_n + Sk g±;  δe±: St (½G_e ± G_d) + Sk b±;  δp±: Sk c±
        gnp = _axpy(Sk, gkp, _axpy(St, Gn, gnp))
        gnm = _axpy(Sk, gkm, _axpy(St, Gn, gnm))
        bp = (St * (0.5 * Ge[0] + Gd[0]) + Sk * bkp[0], St * (0.5 * Ge[1] + Gd[1]) + Sk * bkp[1],
              St * (0.5 * Ge[2] + Gd[2]) + Sk * bkp[2])
        bm = (St * (0.5 * Ge[0] - Gd[0]) + Sk * bkm[0], St * (0.5 * Ge[1] - Gd[1]) + Sk * bkm[1],
              St * (0.5 * Ge[2] - Gd[2]) + Sk * bkm[2])
        b1p = _axpy(A0, bp, b1p)
        b2p = _axpy(A1, bp, b2p)
        b1m = _axpy(A0, bm, b1m)
        b2m = _axpy(A1, bm, b2m)
        if k == 0:
            c0p = (Sk * ckp[0], Sk * ckp[1], Sk * ckp[2])
            c0m = (Sk * ckm[0], Sk * ckm[1], Sk * ckm[2])
        else:
            c1p = (Sk * ckp[0], Sk * ckp[1], Sk * ckp[2])
            c1m = (Sk * ckm[0], Sk * ckm[1], Sk * ckm[2])
    return energy, gnp, gnm, b1p, b2p, b1m, b2m, c0p, c1p, c0m, c1m


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def in_plane_facet_forces(x, fdofs, fgrad, fpA, fnu, fw, fh, yarnA, yarnD, alpha, f):
    """Interior-facet terms f_i += ∂/∂v_i of Σ_q w Σ_k D_g,k [−{κ_g}(A·ν)θ_g + (α/2h)(A·ν)²θ_g²]
    (module docstring); arrays as bending.interior_facet_forces (side rows r = 2e + s,
    point rows r n_fq + q), fpA (2 n_f, 6, n_yarns). Returns Π_g's facet part.
    (:func:`bending_and_in_plane_facet_forces` without the out-of-plane term.)"""
    return bending_and_in_plane_facet_forces(x, fdofs, fgrad, NO_PD2, NO_MQ, NO_MW, fnu, fw, fh,
                                             NO_M, alpha, 0.0, 0.0, fpA, yarnA, yarnD, f)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def bending_and_in_plane_facet_forces(x, fdofs, fgrad, fpd2, fmq, fmw, fnu, fw, fh, M, alpha,
                                      D_bar, sym, fpA, yarnA, yarnD, f):
    """bending.interior_facet_forces and :func:`in_plane_facet_forces` in one loop over
    the interior facets (same tables, arguments as theirs): the sides' tangents and normals are
    computed once per facet point and both terms go into ``f`` in one pass over each side's
    nodes. The same sum as the two loops. Returns Π_g's facet part. An empty ``fpd2``
    (:data:`NO_PD2`): the yarns' terms only."""
    n_f, n_fq = fw.shape[0], fw.shape[1]
    pen = alpha * D_bar
    bending = fpd2.shape[0] > 0
    zero = (0.0, 0.0, 0.0)
    energy = 0.0
    for e in range(n_f):
        rp = 2 * e
        rm = rp + 1
        nu0, nu1 = fnu[e, 0], fnu[e, 1]
        ih = 1.0 / fh[e]
        xp = node_positions(x, fdofs, rp)
        xm = node_positions(x, fdofs, rm)
        Hp = Hm = zero
        if bending and sym != 0.0:
            Hp = projected_second_derivative(xp, rp, fpd2)
            Hm = projected_second_derivative(xm, rm, fpd2)
        pp = _yarn_second_derivatives(xp, rp, fpA)
        pm = _yarn_second_derivatives(xm, rm, fpA)
        for q in range(n_fq):
            gp = rp * n_fq + q
            gm = rm * n_fq + q
            a1p, a2p, npl, icp = side_frame(xp, fgrad, gp)
            a1m, a2m, nmi, icm = side_frame(xm, fgrad, gm)
            w = fw[e, q]
            # the yarns' in-plane bending
            en, gnp, gnm, b1p, b2p, b1m, b2m, c0p, c1p, c0m, c1m = yarn_facet_terms(
                npl, nmi, a1p, a2p, a1m, a2m, pp, pm, nu0, nu1, ih, w, yarnA, yarnD, alpha)
            energy += en
            B = 0.0
            if bending:
                # out-of-plane bending: (−{M_νν} + α D̄/h θ) δθ + B (P:δκ⁺ + P:δκ⁻)
                kink = point_kink_angle(a1p, a2p, npl, nmi, -nu1, nu0)
                Mnn = 0.5 * (normal_moment(M, fmq, rp, fmw, gp, nu0, nu1)
                             + normal_moment(M, fmq, rm, fmw, gm, nu0, nu1))
                A = w * (-Mnn + pen * ih * kink[0])
                B = -sym * w * kink[0]
                hp, k1p, k2p, hm = kink_force_terms(kink, npl, nmi, -nu1, nu0, A, B, Hp, Hm)
                gnp = _axpy(1.0, hp, gnp)
                gnm = _axpy(1.0, hm, gnm)
                b1p = _axpy(1.0, k1p, b1p)
                b2p = _axpy(1.0, k2p, b2p)
            _add_variation(f, fdofs, rp, fgrad, gp, fpd2, B, fpA, a1p, a2p, npl, icp, gnp, b1p,
                           b2p, c0p, c1p)
            _add_variation(f, fdofs, rm, fgrad, gm, fpd2, B, fpA, a1m, a2m, nmi, icm, gnm, b1m,
                           b2m, c0m, c1m)
    return energy


class NumbaInPlaneBending:
    """f = ∂Π_g/∂x of a P2 ply by the numba loops above (same attributes as
    :class:`UFLInPlaneBending`: ``f_g``, ``force``, ``energy``). ``energy()`` is Π_g at the
    positions of the last :meth:`force` (summed over ranks). ``interior_facets``: the
    :class:`bending.BendingFacets` of the ply's interior facets at ``facet_degree``
    (NumbaBending.interior), to share instead of building them again."""

    def __init__(self, ply: PlyDiscretisation, alpha=8.0, facet_degree=2, interior_facets=None):
        self.ply, self.alpha = _p2_ply(ply), float(alpha)
        msh = ply.msh
        yarns = ply_yarns(ply)
        self.yarnA = np.ascontiguousarray([A for A, _ in yarns], dtype=float).reshape(-1, 2)
        self.yarnD = np.ascontiguousarray([D for _, D in yarns], dtype=float)
        n_own = ply.cell_dofs.shape[0]
        cell_dofs_all = np.ascontiguousarray(compat.cell_dofs(ply.V), dtype=np.int64)
        n_all = cell_dofs_all.shape[0]
        xy_all = msh.geometry.x[:, :2][compat.geometry_cell_nodes(msh)[:n_all]]
        d2_all = reference_second_derivatives(msh, 2, n_all)
        pA_all = yarn_projected_second_derivatives(d2_all, yarns)
        self.pA_cells = np.ascontiguousarray(pA_all[:n_own])
        nq = ply.dNdX.shape[1]
        self.grad_cells = np.ascontiguousarray(ply.dNdX.reshape(n_own * nq, -1, 2))
        # interior facets: the bending kernel's tables (dofs, ∇φ at the edge points, ν, w, h),
        # those of the ply's NumbaBending when it has one (same facets, same rule), else built
        if interior_facets is None:
            off, f2c, _, n_own_f = compat.facet_cell_topology(msh)
            interior = np.flatnonzero(np.diff(off)[:n_own_f] == 2)
            cells_i = np.stack([f2c[off[interior]], f2c[off[interior] + 1]], axis=1)
            qdofs_all = np.ascontiguousarray(
                compat.cell_dofs(compat.quadrature_space(msh, 2, 3)), dtype=np.int64)
            interior_facets = BendingFacets(ply, interior, cells_i, cell_dofs_all, d2_all,
                                            qdofs_all, xy_all, facet_degree, 2)
        self.facets = interior_facets
        nd = cell_dofs_all.shape[1]
        self.fdofs = self.facets.dofs.reshape(-1, nd)
        self.fgrad = self.facets.grad.reshape(-1, nd, 2)
        self.fpA = np.ascontiguousarray(pA_all[self.facets.cells.reshape(-1)])   # rows 2e + s
        self.f_g = fem.Function(ply.V, name="in_plane_bending_force")
        self._energy = 0.0

    def force(self) -> np.ndarray:
        """The force (owned entries summed over processes); the array."""
        p = self.ply
        f = self.f_g.x.array
        f[:] = 0.0
        fc = self.facets
        e = in_plane_cell_forces(p.x, p.cell_dofs, self.grad_cells, self.pA_cells, p.wdet,
                                 self.yarnA, self.yarnD, f)
        e += in_plane_facet_forces(p.x, self.fdofs, self.fgrad, self.fpA, fc.nu, fc.w, fc.h,
                                   self.yarnA, self.yarnD, self.alpha, f)
        self._energy = e
        compat.scatter_reverse_add(self.f_g)
        return f

    def add_facet_forces_with_bending(self, bending, sym: float, f: np.ndarray) -> None:
        """The interior-facet terms of ``bending`` (the ply's bending.NumbaBending, on
        these facet tables) and of this term added to ``f`` in one loop
        (:func:`bending_and_in_plane_facet_forces`; ``sym`` its symmetrising factor); the cell
        term is computed elsewhere (membrane.shell_forces, in the material pass), so ``energy()``
        then has Π_g's facet part only. Called by NumbaBending.force(in_plane=self)."""
        fi = self.facets
        if bending.interior is not fi or bending.alpha != self.alpha:
            raise ValueError("in-plane bending fused with the bending facets needs the same "
                             "interior facet tables and penalty")
        dofs, grad, pd2, mq, mw = bending.interior_facet_arrays
        self._energy = bending_and_in_plane_facet_forces(
            self.ply.x, dofs, grad, pd2, mq, mw, fi.nu, fi.w, fi.h, bending.point_moments,
            self.alpha, bending.D_bar, sym, self.fpA, self.yarnA, self.yarnD, f)

    def energy(self) -> float:
        return float(self.ply.msh.comm.allreduce(self._energy))


def eigenvalue_bound(ply: PlyDiscretisation, comm, alpha=8.0) -> float:
    """λ_g = IN_PLANE_LAMBDA_MAX_H4 (α/8) max D_g / (ρ_A ℓ_min⁴): the bound of the in-plane
    bending operator's largest eigenvalue (K w = λ M w with the HRZ-lumped mass), ℓ_min the
    shortest cell edge, ρ_A after mass scaling; 0 without in-plane bending."""
    law = ply.law
    Dg = max(law.in_plane_bending_warp, law.in_plane_bending_weft)
    if Dg <= 0.0:
        return 0.0
    l_min = shortest_edge(ply, comm)
    return (IN_PLANE_LAMBDA_MAX_H4 * (alpha / 8.0) * Dg
            / (ply.areal_density * ply.mass_scaling * l_min ** 4))


# --- the term -----------------------------------------------------------------------------------

class InPlaneBendingTerm(Term):
    """The in-plane yarn bending force f = ∂Π_g/∂x of a P2 ply (module docstring; a term of
    :mod:`fenicsx_drape.physics.term`): :class:`NumbaInPlaneBending` or, with
    ``assembly = "ufl"``, the definition :class:`UFLInPlaneBending`.

    Fused (numba, on a ply whose bending term's cell term is in the membrane pass): its cell
    term rides in the membrane term's pass (``membrane.yarns``) and its facet terms in the
    bending facet loop (``bending.in_plane``), on the bending term's facet tables; it has no
    loop of its own and ``force()`` is None. Otherwise its own loops, in ``force()`` (summed
    over processes there).

    Stable step: its operator acts on the membrane's dofs, so its largest eigenvalue
    (:func:`eigenvalue_bound`; divided by the square of bending.bending_step_factor once
    deformed, as the bending bound follows the thinned cells) adds to the membrane term's
    (``adds_eigenvalue_to``).
    """

    name = "in-plane bending"
    adds_to = INTERNAL
    adds_eigenvalue_to = "membrane"

    def __init__(self, state, alpha=8.0, assembly="numba", membrane=None, bending=None):
        self.state = state
        ply = state.ply
        self.alpha = float(alpha)
        if assembly == "numba":
            shared = bending.bend.interior if bending is not None else None
            self.in_plane = NumbaInPlaneBending(ply, alpha=alpha, interior_facets=shared)
        else:
            self.in_plane = UFLInPlaneBending(ply, alpha=alpha)
        self.fused = False
        self.membrane, self.bending = membrane, bending
        if bending is not None and bending.fused_cells and assembly == "numba":
            self.fuse(True)
        if membrane is not None:
            membrane.same_dofs.append(self)
        self.reference_eigenvalue = -1.0       # < 0: not yet computed

    def fuse(self, on: bool) -> None:
        """Ride in the membrane pass and the bending facet loop (``on``) or run its own loops."""
        self.fused = bool(on)
        yarns = (self.in_plane.yarnA, self.in_plane.yarnD)
        self.membrane.yarns = yarns if on else NO_YARNS
        self.bending.in_plane = self.in_plane if on else None

    def force(self):
        return None if self.fused else self.in_plane.force()

    def eigenvalue(self, comm, deformed: bool = False) -> float:
        if self.reference_eigenvalue < 0.0:
            self.reference_eigenvalue = eigenvalue_bound(self.state.ply, comm, self.alpha)
        lam = self.reference_eigenvalue
        if deformed and lam > 0.0:
            f = bending_step_factor(self.state.ply, comm)[0]
            return lam / f ** 2
        return lam

    def energy(self) -> float:
        return self.in_plane.energy()
