r"""Hand-written numba loops for the bending internal force (DESIGN §4b): the fast path of
:class:`fenicsx_drape.physics.shell.UFLBending`, which stays the definition.

The virtual work assembled (the forms of :mod:`fenicsx_drape.physics.bending` plus the symmetrising
term of UFLBending), with v the virtual displacement:

    δW_b = Σ_T ∫_T M_ref : δκ dA₀                                                   (cell)
         + Σ_F ∫_F [(−{M_νν} + α D̄/h_F θ) δθ − ½ (ν·D⁰[δκ⁺]·ν + ν·D⁰[δκ⁻]·ν) θ] ds₀  (interior)
         + Σ_Γ ∫_Γ [(−M_νν + α D̄/h_F θ_b) δθ_b − ν·D⁰[δκ]·ν θ_b] ds₀              (clamped)

(the D⁰ terms only with ``symmetric=True``), and f_i = ∂δW_b/∂v_i. Quadrature: the cell term on
the degree-2 default triangle rule (the points of M_ref), the facet terms on basix's default
interval rule of ``facet_degree`` mapped onto the physical edge: the rules FFCx uses, so the
two paths agree to round-off (tests/test_bending_numba.py: ≤ 1e-11 relative).

Kinematics at a point, from one side's straight P2 cell (dofs x_i, basis gradients ∇φ_i and
constant second derivatives φ_i,αβ):

    a_α = Σ_i x_i φ_i,α,   c = a₁ × a₂,   n = c/|c|,   x,αβ = Σ_i x_i φ_i,αβ,   κ_αβ = n·x,αβ.

Variations used throughout (δ = directional derivative along v, P any constant symmetric 2×2):

    δn = (I − n⊗n) δc / |c|,   δc = δa₁ × a₂ + a₁ × δa₂,
    g·δn = h·δc = δa₁·(a₂ × h) + δa₂·(h × a₁),    h = (g − (g·n) n)/|c|,
    P : δκ = δn·H_P + n·Σ_i v_i (P : ∇∇φ_i),       H_P = Σ_i x_i (P : ∇∇φ_i),

so a term g·δn + B·(P:δκ) contributes f_i += (a₂ × h̃) φ_i,1 + (h̃ × a₁) φ_i,2 + B (P:∇∇φ_i) n
with h̃ = (ĝ − (ĝ·n) n)/|c|, ĝ = g + B H_P (the normal's variation is linear in g).

Kink angle (interior facet, '+' = dolfinx's first cell of the facet): ν the reference unit
normal out of '+', τ = (−ν₂, ν₁), t̃ = F⁺τ = τ₁ a₁⁺ + τ₂ a₂⁺, t = t̃/|t̃|,

    s = (n⁺ × n⁻)·t,   c = n⁺·n⁻,   θ = 2 atan(s/(1 + c)),
    θ_s = ∂θ/∂s = 2(1 + c)/((1 + c)² + s²),   θ_c = ∂θ/∂c = −2 s/((1 + c)² + s²)

(not simplified with s² + c² = 1: exactly the derivative UFL takes of the same expression),

    δθ = g⁺·δn⁺ + g⁻·δn⁻ + g_t·δt,
    g⁺ = θ_s (n⁻ × t) + θ_c n⁻,   g⁻ = θ_s (t × n⁺) + θ_c n⁺,   g_t = θ_s (n⁺ × n⁻),
    g_t·δt = k·δt̃,  k = (g_t − (g_t·t) t)/|t̃|,   δt̃ = τ₁ δa₁⁺ + τ₂ δa₂⁺,

so the '+' side also gets (τ₁ k) φ_i,1 + (τ₂ k) φ_i,2. Clamped edge (one cell, ν outward,
n̂ the clamp's prescribed unit normal): s_b = (n × n̂)·t, c_b = n·n̂, the same θ(s, c) and
g_n = θ_s (n̂ × t) + θ_c n̂, g_t = θ_s (n × n̂).

Coefficients per facet point (weight w = w_q |F|, h_F = |F| the edge length):
A = w(−M_νν + α D̄/h_F θ) multiplies δθ; B = −½ w θ (interior, each side) or −w θ (clamp)
multiplies P:δκ with P = the dual of ν·D⁰[·]·ν (:func:`reference_moment_projector`).
M_νν = ν·M·ν, M the DG1 facet moment of a side at the point, i.e. the linear field through the
cell's three M_ref values (``FacetMoment``'s DG1), {M_νν} the mean of both sides.

Compiled with fastmath (reassociation and FMA contraction; no NaN/inf tests are made here):
≈ 17 % faster (CPU time, benchmarks/bending_cost.py) and still within 2.1e-13 relative of the
UFL force on the test meshes. A variant with per-cell inverse Jacobians and reference-cell
tables instead of per-facet gradient tables (3× less memory) measured 9 % *slower*: the loops
are bound by arithmetic, not by memory (the same loop over 96 facets, all in cache, costs per
facet what it costs over a ply's 2640). Reading each side's six node positions once
(:func:`node_positions`) instead of at every point: −13 %.

The interior facets go by blocks of points (:func:`interior_facet_forces`), as the law does: a
scalar pass gathers the sides' tangents, H_P and {M_νν}, the kink and all force coefficients
are computed in one loop over the block's points that LLVM vectorises (θ without libm:
:func:`_half_angle`), and a last pass adds each side's points into a local force scattered once
per facet. On the 10 mm 4-ply demo (interleaved runs in one process, median of the per-round
ratios, three runs): 0.81–0.86 of the point-by-point loop's time. The vectorised point loop
itself is ≈ 6 % of the total; the gathers and the scatter are the rest. Moving the tangents and
the nodes' forces into the vectorised loop too (the side's node positions and per-point gradient
tables copied into the block) measured 0.85 against 0.81 for this loop in the same runs, and
compiled in 195 s instead of 50: numba's loops over the six nodes are not unrolled before
LLVM's vectoriser (with a second array for the tables, or with the loops left as loops, nothing
was vectorised: 1.35× the point-by-point loop); the six nodes had to be written out by hand.

Parallel (as dolfinx assembles): cell term over the owned cells, interior facets over the owned
facets with two (owned or ghost) cells, clamped facets over the owned tagged facets with one
cell; forces go into the local array (ghost entries included) and the caller adds them across
processes (compat.scatter_reverse_add). M_ref of ghost cells comes from a degree-2 quadrature
Function filled on the owned cells and scattered forward.
"""

from __future__ import annotations

import numba
import numpy as np
from dolfinx import fem

from fenicsx_drape import compat
from fenicsx_drape.physics.shell import (PlyDiscretisation, _assemble_into, bending_facet_tags, edge_moment_form,
                    reference_second_derivatives)

__all__ = ["NumbaBending", "BendingFacets", "reference_moment_projector", "bending_cell_forces",
           "interior_facet_forces", "clamped_facet_forces", "facet_block"]


# --- small 3-vector algebra on tuples (no allocation inside the loops) --------------------------
# The helpers that return tuples are inlined by numba (inline="always"): left to LLVM their
# results went through memory, and interior_facet_forces on a 10 mm demo ply took 1127 against
# 498 ns per cell (minimum of 12 interleaved runs in one process, equal to 6e-16).

@numba.njit(cache=True, fastmath=True, inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@numba.njit(cache=True, fastmath=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _unit(v):
    """(v/|v|, 1/|v|)."""
    i = 1.0 / np.sqrt(_dot(v, v))
    return (v[0] * i, v[1] * i, v[2] * i), i


@numba.njit(cache=True, fastmath=True, inline="always")
def node_positions(x, dofs, r):
    """The positions x_i of the six nodes dofs[r] of a P2 cell as six 3-tuples. Read once per
    cell or facet side and indexed by loops of a fixed length, they stay in registers: not read
    again after each store into a force array (which the compiler cannot tell apart from x),
    −13 % on the interior-facet loop."""
    d0, d1, d2 = 3 * dofs[r, 0], 3 * dofs[r, 1], 3 * dofs[r, 2]
    d3, d4, d5 = 3 * dofs[r, 3], 3 * dofs[r, 4], 3 * dofs[r, 5]
    return ((x[d0], x[d0 + 1], x[d0 + 2]), (x[d1], x[d1 + 1], x[d1 + 2]),
            (x[d2], x[d2 + 1], x[d2 + 2]), (x[d3], x[d3 + 1], x[d3 + 2]),
            (x[d4], x[d4 + 1], x[d4 + 2]), (x[d5], x[d5 + 1], x[d5 + 2]))


@numba.njit(cache=True, fastmath=True, inline="always")
def _tangent_gradients(xs, grad, g):
    """a₁ = Σ_i x_i φ_i,1, a₂ = Σ_i x_i φ_i,2 with xs = :func:`node_positions` (P2) and
    ∇φ_i = grad[g, i]."""
    a10 = a11 = a12 = a20 = a21 = a22 = 0.0
    for i in range(6):
        gx = grad[g, i, 0]
        gy = grad[g, i, 1]
        x0, x1, x2 = xs[i]
        a10 += x0 * gx
        a11 += x1 * gx
        a12 += x2 * gx
        a20 += x0 * gy
        a21 += x1 * gy
        a22 += x2 * gy
    return (a10, a11, a12), (a20, a21, a22)


@numba.njit(cache=True, fastmath=True, inline="always")
def _projected_second_derivative(xs, r, pd2):
    """H_P = Σ_i x_i (P : ∇∇φ_i), xs = :func:`node_positions` (P2), the numbers P : ∇∇φ_i in
    pd2[r]."""
    h0 = h1 = h2 = 0.0
    for i in range(6):
        p = pd2[r, i]
        x0, x1, x2 = xs[i]
        h0 += x0 * p
        h1 += x1 * p
        h2 += x2 * p
    return (h0, h1, h2)


@numba.njit(cache=True, fastmath=True, inline="always")
def _side_frame(xs, grad, g):
    """(a₁, a₂, n, 1/|a₁ × a₂|) at point row g: tangents (:func:`_tangent_gradients`) and the
    unit normal n = a₁ × a₂/|a₁ × a₂|."""
    a1, a2 = _tangent_gradients(xs, grad, g)
    n, inv_c = _unit(_cross(a1, a2))
    return a1, a2, n, inv_c


@numba.njit(cache=True, fastmath=True, inline="always")
def cell_second_derivatives(xs, d2NdX2, c):
    """x,11, x,22, x,12 = Σ_i x_i φ_i,αβ of straight P2 cell c (constant on it), xs =
    :func:`node_positions`, d2NdX2 (n_cells, 6, 3) = (φ,11, φ,22, φ,12)."""
    h00 = h01 = h02 = h10 = h11 = h12 = h20 = h21 = h22 = 0.0
    for i in range(6):
        x0, x1, x2 = xs[i]
        b0, b1, b2 = d2NdX2[c, i, 0], d2NdX2[c, i, 1], d2NdX2[c, i, 2]
        h00 += x0 * b0
        h01 += x0 * b1
        h02 += x0 * b2
        h10 += x1 * b0
        h11 += x1 * b1
        h12 += x1 * b2
        h20 += x2 * b0
        h21 += x2 * b1
        h22 += x2 * b2
    return (h00, h10, h20), (h01, h11, h21), (h02, h12, h22)


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _normal_variation_terms(a1, a2, n, inv_c, gn_, b1, b2, B):
    """(r₁, r₂, B n) such that f_i += r₁ φ_i,1 + r₂ φ_i,2 + (P:∇∇φ_i) B n is the force of
    ĝ·δn + b₁·δa₁ + b₂·δa₂ + B n·δ(P:∇∇x): r₁ = a₂ × h + b₁, r₂ = h × a₁ + b₂,
    h = (ĝ − (ĝ·n) n)/|c| (module docstring)."""
    gn = _dot(gn_, n)
    h = ((gn_[0] - gn * n[0]) * inv_c, (gn_[1] - gn * n[1]) * inv_c, (gn_[2] - gn * n[2]) * inv_c)
    r1 = _cross(a2, h)
    r2 = _cross(h, a1)
    return ((r1[0] + b1[0], r1[1] + b1[1], r1[2] + b1[2]),
            (r2[0] + b2[0], r2[1] + b2[1], r2[2] + b2[2]), (B * n[0], B * n[1], B * n[2]))


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _add_normal_variation(f, dofs, r, grad, g, pd2, a1, a2, n, inv_c, gn_, b1, b2, B):
    """f_i += r₁ φ_i,1 + r₂ φ_i,2 + B (P:∇∇φ_i) n (:func:`_normal_variation_terms`) for the
    nodes dofs[r] (∇φ_i = grad[g, i], P:∇∇φ_i = pd2[r, i]): the force of
    ĝ·δn + b₁·δa₁ + b₂·δa₂ + B n·δ(P:∇∇x)."""
    (r10, r11, r12), (r20, r21, r22), (n0, n1, n2) = _normal_variation_terms(
        a1, a2, n, inv_c, gn_, b1, b2, B)
    for i in range(dofs.shape[1]):
        d = 3 * dofs[r, i]
        gx = grad[g, i, 0]
        gy = grad[g, i, 1]
        p = pd2[r, i]
        f[d] += r10 * gx + r20 * gy + n0 * p
        f[d + 1] += r11 * gx + r21 * gy + n1 * p
        f[d + 2] += r12 * gx + r22 * gy + n2 * p


#: Taylor coefficients (−1)ᵏ/(2k + 1), k = 0…11, of atan(y)/y in y²: on |y| ≤ tan(π/16) the
#: first term left out is below 2e-17 of the sum
ATAN_TAYLOR = tuple((-1.0) ** k / (2 * k + 1) for k in range(12))


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _half_angle(s, c):
    """θ = 2 atan(s/(1 + c)) and its partial derivatives θ_s, θ_c (module docstring).

    atan without libm (whose call does not vectorise): with e = 1 + c ≥ 0 and y = tan(θ/2) =
    s/e, three half-angle steps tan(φ/2) = y/(1 + √(1 + y²)), the first written
    s/(e + √(e² + s²)) (no overflow as e → 0), give y₃ = tan(θ/16), |y₃| < tan(π/16) for
    |θ| < π, and θ = 16 atan(y₃) by the Taylor series of :data:`ATAN_TAYLOR`
    (tests/test_bending_numba.py: within 2e-15 of 2 atan(s/(1 + c)) over (−π, π))."""
    e = 1.0 + c
    den = e * e + s * s
    y = s / (e + np.sqrt(den))
    y = y / (1.0 + np.sqrt(1.0 + y * y))
    y = y / (1.0 + np.sqrt(1.0 + y * y))
    z = y * y
    a = ATAN_TAYLOR            # Horner, written out: a loop here would stay a loop
    p = (((((((((((a[11] * z + a[10]) * z + a[9]) * z + a[8]) * z + a[7]) * z + a[6]) * z
                + a[5]) * z + a[4]) * z + a[3]) * z + a[2]) * z + a[1]) * z + a[0])
    return 16.0 * y * p, 2.0 * e / den, -2.0 * s / den


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _normal_moment(M, mq, r, mw, g, nu0, nu1):
    """M_νν = ν·M·ν of the DG1 facet moment at a facet point: Σ_k mw[g, k] M[mq[r, k]]."""
    m = 0.0
    for k in range(mq.shape[1]):
        j = mq[r, k]
        m += mw[g, k] * (M[j, 0] * nu0 * nu0 + M[j, 1] * nu1 * nu1 + 2.0 * M[j, 2] * nu0 * nu1)
    return m


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _row_normal_moments(M, mq, r, nu0, nu1):
    """ν·M_j·ν of the three DG1 rows j = mq[r, k] (k = 0, 1, 2) of facet side r: the facet
    point's M_νν is then Σ_k mw[g, k] (ν·M_j·ν), as in :func:`_normal_moment`, with the rows
    read once per facet side instead of once per point."""
    j0, j1, j2 = mq[r, 0], mq[r, 1], mq[r, 2]
    a, b, c = nu0 * nu0, nu1 * nu1, 2.0 * nu0 * nu1
    return (M[j0, 0] * a + M[j0, 1] * b + M[j0, 2] * c,
            M[j1, 0] * a + M[j1, 1] * b + M[j1, 2] * c,
            M[j2, 0] * a + M[j2, 1] * b + M[j2, 2] * c)


# --- the loops ------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy", fastmath=True)
def bending_cell_forces(x, cell_dofs, dNdX, d2NdX2, wdet, M, f):
    """Cell term f_i += Σ_q w_q|J| ∂(M_ref : δκ)/∂v_i over the given (owned) cells.

    M_ref : δκ = δn·H_M + n·Σ_i v_i (M : ∇∇φ_i), H_M = Σ_i x_i (M : ∇∇φ_i) (module docstring,
    P = M_ref at the point, M : ∇∇φ = M11 φ,11 + M22 φ,22 + 2 M12 φ,12). x: (3 n_nodes,);
    cell_dofs (n_cells, 6); dNdX (n_cells, n_q, 6, 2); d2NdX2 (n_cells, 6, 3) (φ,11 φ,22 φ,12);
    wdet (n_cells, n_q); M (n_cells n_q, 3) (M11, M22, M12); f (3 n_nodes,), *added to*.
    """
    n_cells, n_q = dNdX.shape[0], dNdX.shape[1]
    for c in range(n_cells):
        xs = node_positions(x, cell_dofs, c)
        # x,11 x,22 x,12 (constant on the straight cell): h{k}{j}, k the component
        (h00, h10, h20), (h01, h11, h21), (h02, h12, h22) = cell_second_derivatives(xs, d2NdX2, c)
        for q in range(n_q):
            p = c * n_q + q
            w = wdet[c, q]
            m11, m22, m12 = w * M[p, 0], w * M[p, 1], w * M[p, 2]
            a1, a2, n, inv_c = _side_frame(xs, dNdX[c], q)
            # w H_M and its normal projection h = (H − (H·n) n)/|c|
            g0 = m11 * h00 + m22 * h01 + 2.0 * m12 * h02
            g1 = m11 * h10 + m22 * h11 + 2.0 * m12 * h12
            g2 = m11 * h20 + m22 * h21 + 2.0 * m12 * h22
            gn = g0 * n[0] + g1 * n[1] + g2 * n[2]
            hv = ((g0 - gn * n[0]) * inv_c, (g1 - gn * n[1]) * inv_c, (g2 - gn * n[2]) * inv_c)
            r1 = _cross(a2, hv)
            r2 = _cross(hv, a1)
            for i in range(6):
                d = 3 * cell_dofs[c, i]
                gx = dNdX[c, q, i, 0]
                gy = dNdX[c, q, i, 1]
                pp = m11 * d2NdX2[c, i, 0] + m22 * d2NdX2[c, i, 1] + 2.0 * m12 * d2NdX2[c, i, 2]
                f[d] += r1[0] * gx + r2[0] * gy + pp * n[0]
                f[d + 1] += r1[1] * gx + r2[1] * gy + pp * n[1]
                f[d + 2] += r1[2] * gx + r2[2] * gy + pp * n[2]


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def kink_angle(a1p, a2p, npl, nmi, tau0, tau1):
    """The kink angle across an interior facet at one point (module docstring), from the '+'
    side's tangents a₁⁺, a₂⁺, both unit normals and τ = (τ₀, τ₁) (a clamped edge: n⁻ = n̂,
    the clamp's normal, and the '−' results unused): the tuple
    (θ, θ_s, θ_c, t, 1/|t̃|, n⁺ × n⁻) that :func:`kink_force_terms` takes."""
    t, itt = _unit((tau0 * a1p[0] + tau1 * a2p[0], tau0 * a1p[1] + tau1 * a2p[1],
                    tau0 * a1p[2] + tau1 * a2p[2]))
    nxn = _cross(npl, nmi)
    th, th_s, th_c = _half_angle(_dot(nxn, t), _dot(npl, nmi))
    return th, th_s, th_c, t, itt, nxn


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def kink_force_terms(kink, npl, nmi, tau0, tau1, A, B, Hp, Hm):
    """Coefficients of the force of A δθ + B (P:δκ⁺ + P:δκ⁻) at an interior facet point, with
    ``kink`` from :func:`kink_angle`: (ĝ⁺, b₁⁺, b₂⁺, ĝ⁻), ĝ± = A g± + B H± the
    normal-variation vectors of the two sides and b₁⁺ = τ₀ k, b₂⁺ = τ₁ k the '+' tangent's
    (f_i += b₁ φ_i,1 + b₂ φ_i,2 on '+'; :func:`_add_normal_variation` takes them)."""
    _, th_s, th_c, t, itt, nxn = kink
    # '+' side: A g⁺ + B H⁺, g⁺ = θ_s (n⁻ × t) + θ_c n⁻, plus the tangent's A k·δt̃
    u = _cross(nmi, t)
    gvp = (A * (th_s * u[0] + th_c * nmi[0]) + B * Hp[0],
           A * (th_s * u[1] + th_c * nmi[1]) + B * Hp[1],
           A * (th_s * u[2] + th_c * nmi[2]) + B * Hp[2])
    at = A * th_s * itt
    gtt = _dot(nxn, t)
    k = (at * (nxn[0] - gtt * t[0]), at * (nxn[1] - gtt * t[1]), at * (nxn[2] - gtt * t[2]))
    # '−' side: A g⁻ + B H⁻, g⁻ = θ_s (t × n⁺) + θ_c n⁺
    u = _cross(t, npl)
    gvm = (A * (th_s * u[0] + th_c * npl[0]) + B * Hm[0],
           A * (th_s * u[1] + th_c * npl[1]) + B * Hm[1],
           A * (th_s * u[2] + th_c * npl[2]) + B * Hm[2])
    return gvp, (tau0 * k[0], tau0 * k[1], tau0 * k[2]), (tau1 * k[0], tau1 * k[1], tau1 * k[2]), gvm


#: Points per block of :func:`interior_facet_forces` (whole facets: FACET_BLOCK // n_fq of them)
FACET_BLOCK = 48
#: Rows of its block buffer, quantity r of point j at block[r·FACET_BLOCK + j]. In: the
#: tangents a₁, a₂ of the '+' and '−' sides, H_P of both sides (0 without the symmetrising
#: term), {M_νν}, w, α D̄/h_F and τ (two rows). Out: each side's (r₁, r₂, B n) of
#: :func:`_normal_variation_terms`, 9 rows. Last, the local force of the side being added.
ROW_A1P, ROW_A2P, ROW_A1M, ROW_A2M, ROW_HP, ROW_HM = 0, 3, 6, 9, 12, 15
ROW_MNN, ROW_W, ROW_PEN, ROW_TAU = 18, 19, 20, 21
ROW_PLUS, ROW_MINUS = 23, 32
ROW_LOCAL = 41                        # a side's local force (18 of the row's entries)
FACET_ROWS = 42


def facet_block() -> np.ndarray:
    """The block buffer of :func:`interior_facet_forces` (made once: the step allocates
    nothing)."""
    return np.zeros(FACET_ROWS * FACET_BLOCK)


@numba.njit(cache=True, fastmath=True, inline="always")
def _get3(block, r, j):
    """The 3-vector of point j at rows r, r + 1, r + 2 of a facet block."""
    nb = FACET_BLOCK
    return (block[r * nb + j], block[(r + 1) * nb + j], block[(r + 2) * nb + j])


@numba.njit(cache=True, fastmath=True, inline="always")
def _put3(block, r, j, v):
    """Store the 3-vector v as point j's rows r, r + 1, r + 2 of a facet block."""
    nb = FACET_BLOCK
    block[r * nb + j] = v[0]
    block[(r + 1) * nb + j] = v[1]
    block[(r + 2) * nb + j] = v[2]


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def facet_point_terms(block, n_points, sym):
    """At each of the block's points j < n_points: both normals, the kink θ
    (:func:`kink_angle`), A = w(−{M_νν} + α D̄/h_F θ), B = −sym·w θ, the normal-variation
    vectors (:func:`kink_force_terms`) and each side's (r₁, r₂, B n) into the out rows.
    Every quantity of a point at a fixed offset of one array, the helpers inlined and θ without
    libm (:func:`_half_angle`): LLVM vectorises the loop across the points."""
    nb = FACET_BLOCK
    zero = (0.0, 0.0, 0.0)
    for j in range(n_points):
        a1p = _get3(block, ROW_A1P, j)
        a2p = _get3(block, ROW_A2P, j)
        a1m = _get3(block, ROW_A1M, j)
        a2m = _get3(block, ROW_A2M, j)
        tau0 = block[ROW_TAU * nb + j]
        tau1 = block[(ROW_TAU + 1) * nb + j]
        w = block[ROW_W * nb + j]
        npl, icp = _unit(_cross(a1p, a2p))
        nmi, icm = _unit(_cross(a1m, a2m))
        kink = kink_angle(a1p, a2p, npl, nmi, tau0, tau1)
        th = kink[0]
        A = w * (-block[ROW_MNN * nb + j] + block[ROW_PEN * nb + j] * th)
        B = -sym * w * th
        gvp, b1p, b2p, gvm = kink_force_terms(kink, npl, nmi, tau0, tau1, A, B,
                                              _get3(block, ROW_HP, j), _get3(block, ROW_HM, j))
        r1, r2, bn = _normal_variation_terms(a1p, a2p, npl, icp, gvp, b1p, b2p, B)
        _put3(block, ROW_PLUS, j, r1)
        _put3(block, ROW_PLUS + 3, j, r2)
        _put3(block, ROW_PLUS + 6, j, bn)
        r1, r2, bn = _normal_variation_terms(a1m, a2m, nmi, icm, gvm, zero, zero, B)
        _put3(block, ROW_MINUS, j, r1)
        _put3(block, ROW_MINUS + 3, j, r2)
        _put3(block, ROW_MINUS + 6, j, bn)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _add_side_force(f, dofs, r, grad, pd2, block, j0, n_fq, row):
    """f_i += Σ_q r₁ φ_i,1 + r₂ φ_i,2 + B (P:∇∇φ_i) n for the six nodes of side row r, the
    facet's points j0 + q of the block (their (r₁, r₂, B n) at rows row…row + 8): the points
    summed into the local force (row ROW_LOCAL), then each node's force added once and the
    local force zeroed."""
    nb = FACET_BLOCK
    lo = ROW_LOCAL * nb
    for q in range(n_fq):
        j = j0 + q
        g = r * n_fq + q
        r10, r11, r12 = _get3(block, row, j)
        r20, r21, r22 = _get3(block, row + 3, j)
        n0, n1, n2 = _get3(block, row + 6, j)
        for i in range(6):
            gx = grad[g, i, 0]
            gy = grad[g, i, 1]
            p = pd2[r, i]
            block[lo + 3 * i] += r10 * gx + r20 * gy + n0 * p
            block[lo + 3 * i + 1] += r11 * gx + r21 * gy + n1 * p
            block[lo + 3 * i + 2] += r12 * gx + r22 * gy + n2 * p
    for i in range(6):
        d = 3 * dofs[r, i]
        for k in range(3):
            f[d + k] += block[lo + 3 * i + k]
            block[lo + 3 * i + k] = 0.0


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def interior_facet_forces(x, fdofs, fgrad, fpd2, fmq, fmw, fnu, fw, fh, M, alpha, D_bar, sym, f,
                          block):
    """Interior-facet terms f_i += ∂/∂v_i of Σ_q w [(−{M_νν} + α D̄/h θ) δθ + B (P:δκ⁺ + P:δκ⁻)],
    B = −sym·θ (sym = ½ with the symmetrising term, 0 without), see the module docstring.

    Facet e, side s (0 = '+'), facet point q; side row r = 2e + s, point row g = r n_fq + q:
    fdofs (2 n_f, 6) nodes; fgrad (2 n_f n_fq, 6, 2) ∇φ_i; fpd2 (2 n_f, 6) P : ∇∇φ_i;
    fmq (2 n_f, 3) rows of M of the side's cell points; fmw (2 n_f n_fq, 3) DG1 weights of those
    rows at the point; fnu (n_f, 2) ν out of '+'; fw (n_f, n_fq) w_q |F|; fh (n_f,) h_F = |F|;
    M (n_rows, 3) M_ref including the ghost cells; block: :func:`facet_block`.

    By blocks of whole facets (at most FACET_BLOCK points): the sides' tangents, H_P and
    {M_νν} of each point into the block (each side's three moment rows read once per facet,
    :func:`_row_normal_moments`: 0.89–0.96 of the loop's time), the kink and force
    coefficients over the block (:func:`facet_point_terms`, vectorised), then each side's nodes
    once per facet (:func:`_add_side_force`).
    """
    n_f, n_fq = fw.shape[0], fw.shape[1]
    nb = FACET_BLOCK
    if n_fq > nb:
        raise ValueError("interior_facet_forces: more points per facet than FACET_BLOCK")
    if block.size < FACET_ROWS * nb or (n_f and (fdofs.shape[1] != 6 or fmq.shape[1] != 3)):
        raise ValueError("interior_facet_forces: needs facet_block(), P2 sides (6 nodes) and "
                         "DG1 moments (3 rows per side)")
    per_block = nb // n_fq
    pen = alpha * D_bar
    zero = (0.0, 0.0, 0.0)
    for e0 in range(0, n_f, per_block):
        e1 = min(e0 + per_block, n_f)
        for e in range(e0, e1):
            rp = 2 * e
            rm = rp + 1
            nu0, nu1 = fnu[e, 0], fnu[e, 1]
            xp = node_positions(x, fdofs, rp)
            xm = node_positions(x, fdofs, rm)
            Hp = Hm = zero
            if sym != 0.0:
                Hp = _projected_second_derivative(xp, rp, fpd2)
                Hm = _projected_second_derivative(xm, rm, fpd2)
            pen_h = pen / fh[e]
            mp0, mp1, mp2 = _row_normal_moments(M, fmq, rp, nu0, nu1)
            mm0, mm1, mm2 = _row_normal_moments(M, fmq, rm, nu0, nu1)
            for q in range(n_fq):
                j = (e - e0) * n_fq + q
                gp = rp * n_fq + q
                gm = rm * n_fq + q
                a1p, a2p = _tangent_gradients(xp, fgrad, gp)
                a1m, a2m = _tangent_gradients(xm, fgrad, gm)
                _put3(block, ROW_A1P, j, a1p)
                _put3(block, ROW_A2P, j, a2p)
                _put3(block, ROW_A1M, j, a1m)
                _put3(block, ROW_A2M, j, a2m)
                _put3(block, ROW_HP, j, Hp)
                _put3(block, ROW_HM, j, Hm)
                block[ROW_MNN * nb + j] = 0.5 * (fmw[gp, 0] * mp0 + fmw[gp, 1] * mp1
                                                 + fmw[gp, 2] * mp2 + fmw[gm, 0] * mm0
                                                 + fmw[gm, 1] * mm1 + fmw[gm, 2] * mm2)
                block[ROW_W * nb + j] = fw[e, q]
                block[ROW_PEN * nb + j] = pen_h
                block[ROW_TAU * nb + j] = -nu1
                block[(ROW_TAU + 1) * nb + j] = nu0
        facet_point_terms(block, (e1 - e0) * n_fq, sym)
        for e in range(e0, e1):
            j0 = (e - e0) * n_fq
            _add_side_force(f, fdofs, 2 * e, fgrad, fpd2, block, j0, n_fq, ROW_PLUS)
            _add_side_force(f, fdofs, 2 * e + 1, fgrad, fpd2, block, j0, n_fq, ROW_MINUS)


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def clamped_facet_forces(x, bdofs, bgrad, bpd2, bmq, bmw, bnu, bw, bh, bclamp, n_hat, M, alpha,
                         D_bar, sym, f):
    """Clamped-edge terms f_i += ∂/∂v_i of Σ_q w [(−M_νν + α D̄/h θ_b) δθ_b + B P:δκ],
    B = −sym·θ_b (sym = 1 with the symmetrising term, 0 without), θ_b against n̂ = n_hat[k]
    of the facet's clamp k = bclamp[e] (module docstring). Arrays as in
    :func:`interior_facet_forces` with one side (row r = e, point row g = e n_fq + q):
    bdofs (n_b, 6), bgrad (n_b n_fq, 6, 2), bpd2 (n_b, 6), bmq (n_b, 3), bmw (n_b n_fq, 3),
    bnu (n_b, 2) outward, bw (n_b, n_fq), bh (n_b,).
    """
    n_b, n_fq = bw.shape[0], bw.shape[1]
    pen = alpha * D_bar
    for e in range(n_b):
        nu0, nu1 = bnu[e, 0], bnu[e, 1]
        tau0, tau1 = -nu1, nu0
        kc = bclamp[e]
        nh = (n_hat[kc, 0], n_hat[kc, 1], n_hat[kc, 2])
        xs = node_positions(x, bdofs, e)
        H = (0.0, 0.0, 0.0)
        if sym != 0.0:
            H = _projected_second_derivative(xs, e, bpd2)
        for q in range(n_fq):
            g = e * n_fq + q
            a1, a2, n, ic = _side_frame(xs, bgrad, g)
            # the kink against n̂: the interior formulas with n⁻ = n̂ (module docstring)
            kink = kink_angle(a1, a2, n, nh, tau0, tau1)
            th = kink[0]
            Mnn = _normal_moment(M, bmq, e, bmw, g, nu0, nu1)
            w = bw[e, q]
            A = w * (-Mnn + pen / bh[e] * th)
            B = -sym * w * th
            gv, b1, b2, _ = kink_force_terms(kink, n, nh, tau0, tau1, A, B, H, H)
            _add_normal_variation(f, bdofs, e, bgrad, g, bpd2, a1, a2, n, ic, gv, b1, b2, B)


# --- precomputed facet data (numpy, once) -------------------------------------------------------

def reference_moment_projector(nu, law, a1, a2) -> np.ndarray:
    r"""P with P : K = ν·D⁰[K]·ν for every symmetric K (the symmetrising term), as (P11, P22, P12).

    D⁰[K] = D11 χ11 A₁⊗A₁ + D22 χ22 A₂⊗A₂ + 2 D12 χ12 (A₁⊗A₂ + A₂⊗A₁), χ_αβ = A_α·K·A_β
    (shell.reference_moment), so with p_α = A_α·ν
    P = D11 p₁² A₁⊗A₁ + D22 p₂² A₂⊗A₂ + 2 D12 p₁ p₂ (A₁⊗A₂ + A₂⊗A₁). nu: (n, 2)."""
    A1 = np.asarray(a1, dtype=float)
    A2 = np.asarray(a2, dtype=float)
    p1 = nu @ A1
    p2 = nu @ A2
    c1 = law.D11 * p1 ** 2
    c2 = law.D22 * p2 ** 2
    c3 = 2.0 * law.D12 * p1 * p2
    P11 = c1 * A1[0] ** 2 + c2 * A2[0] ** 2 + c3 * 2.0 * A1[0] * A2[0]
    P22 = c1 * A1[1] ** 2 + c2 * A2[1] ** 2 + c3 * 2.0 * A1[1] * A2[1]
    P12 = c1 * A1[0] * A1[1] + c2 * A2[0] * A2[1] + c3 * (A1[0] * A2[1] + A2[0] * A1[1])
    return np.stack([P11, P22, P12], axis=-1)


class BendingFacets:
    """Per-facet tables of one side set (interior: 2 sides, clamped: 1 side), built once.

    For facet e (local index ``facets[e]``), side s with cell c and local facet l (opposite
    vertex l, so its vertices are the other two in increasing order, X_a → X_b):
    edge points X_q = X_a + ξ_q (X_b − X_a) on the interval rule (ξ_q, w_q); ν = unit normal
    out of the first side's cell; ∇φ_i(X_q) = J_c⁻ᵀ ∇_ξ φ_i(ξ_c(X_q)), ξ_c(X) = J_c⁻¹(X − X_0) on
    each side (the same physical points on both sides: the sum does not depend on how FFCx
    orders them, the rule being symmetric); DG1 weights mw_k = Σ_j ψ_j(ξ_c(X_q)) A_jk (ψ the P1
    basis, A the inverse of ψ at the cell's degree-2 points: FacetMoment's DG1); P : ∇∇φ_i
    with P from :func:`reference_moment_projector`.
    """

    def __init__(self, ply: PlyDiscretisation, facets, cells, cell_dofs_all, d2_all, qdofs_all,
                 xy_all, facet_degree: int, n_sides: int):
        msh = ply.msh
        facets = np.asarray(facets, dtype=np.int64)
        cells = np.asarray(cells, dtype=np.int64).reshape(facets.size, n_sides)
        self.facets = facets
        self.cells = cells           # (n, n_sides) the side cells, local indices
        n = facets.size
        _, _, c2f, _ = compat.facet_cell_topology(msh)
        xi_q, w_q = compat.facet_quadrature_rule(facet_degree)
        n_fq = xi_q.size
        # geometry of the facet from the first side
        c0 = cells[:, 0]
        lf0 = np.argmax(c2f[c0] == facets[:, None], axis=1) if n else np.zeros(0, np.int64)
        if n and not np.all(c2f[c0, lf0] == facets):
            raise RuntimeError("bending kernel: a facet is not a facet of its cell")
        others = np.array([[1, 2], [0, 2], [0, 1]])
        Xa = xy_all[c0, others[lf0, 0]]
        Xb = xy_all[c0, others[lf0, 1]]
        Xo = xy_all[c0, lf0]
        if n:
            mid = compat.facet_midpoints(msh, facets)[:, :2]
            if not np.allclose(mid, 0.5 * (Xa + Xb), rtol=0.0,
                               atol=1e-12 * max(1.0, float(np.abs(xy_all).max()))):
                raise RuntimeError("bending kernel: local facet numbering is not 'facet i "
                                   "opposite vertex i' (dolfinx changed?)")
        edge = Xb - Xa
        length = np.linalg.norm(edge, axis=1)
        nu = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / np.where(length > 0, length, 1.0)[:, None]
        flip = np.einsum("ni,ni->n", nu, 0.5 * (Xa + Xb) - Xo) < 0.0
        nu[flip] *= -1.0
        Xq = Xa[:, None, :] + xi_q[None, :, None] * edge[:, None, :]        # (n, n_fq, 2)
        self.nu = np.ascontiguousarray(nu)
        self.h = np.ascontiguousarray(length)
        self.w = np.ascontiguousarray(w_q[None, :] * length[:, None])
        P = reference_moment_projector(nu, ply.law, ply.a1, ply.a2)          # (n, 3)
        # DG1 facet moment: dof_j = Σ_k A_jk M_k (bending.FacetMoment)
        qpts, _ = compat.quadrature_rule(2)
        A = np.linalg.inv(compat.lagrange_tabulate(1, qpts, 0)[0])           # (3, 3)
        n_dofs = cell_dofs_all.shape[1]
        self.dofs = np.zeros((n, n_sides, n_dofs), dtype=np.int64)
        self.grad = np.zeros((n, n_sides, n_fq, n_dofs, 2))
        self.pd2 = np.zeros((n, n_sides, n_dofs))
        self.mq = np.zeros((n, n_sides, qdofs_all.shape[1]), dtype=np.int64)
        self.mw = np.zeros((n, n_sides, n_fq, 3))
        for s in range(n_sides):
            c = cells[:, s]
            xy = xy_all[c]
            J = np.stack([xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]], axis=-1)   # ∂X_i/∂ξ_a
            Jinv = np.linalg.inv(J) if n else np.zeros((0, 2, 2))
            xi = np.einsum("nai,nqi->nqa", Jinv, Xq - xy[:, None, 0, :])       # (n, n_fq, 2)
            pts = xi.reshape(-1, 2)
            tab = compat.lagrange_tabulate(2, pts, 1) if n else np.zeros((3, 0, n_dofs))
            dxi = np.stack([tab[1], tab[2]], axis=-1).reshape(n, n_fq, n_dofs, 2)
            self.grad[:, s] = np.einsum("nqib,nba->nqia", dxi, Jinv)
            self.dofs[:, s] = cell_dofs_all[c]
            d2 = d2_all[c]                                                     # (n, 6, 3)
            self.pd2[:, s] = (P[:, None, 0] * d2[..., 0] + P[:, None, 1] * d2[..., 1]
                              + 2.0 * P[:, None, 2] * d2[..., 2])
            self.mq[:, s] = qdofs_all[c]
            psi = (compat.lagrange_tabulate(1, pts, 0)[0] if n
                   else np.zeros((0, 3))).reshape(n, n_fq, 3)
            self.mw[:, s] = np.einsum("nqj,jk->nqk", psi, A)
        for name in ("dofs", "grad", "pd2", "mq", "mw"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)))

    def kernel_arrays(self):
        """(dofs, grad, pd2, mq, mw) flattened to side rows r = n_sides e + s and point rows
        g = r n_fq + q, as the loops index them (views, no copy)."""
        nd = self.dofs.shape[-1]
        return (self.dofs.reshape(-1, nd), self.grad.reshape(-1, nd, 2),
                self.pd2.reshape(-1, nd), self.mq.reshape(-1, self.mq.shape[-1]),
                self.mw.reshape(-1, 3))


class NumbaBending:
    """Bending internal force of a P2 ply by the numba loops above; same constructor, methods
    and attributes the solver uses as :class:`shell.UFLBending` (``f_b``, ``n_hat``,
    ``moment``, ``set_moments``, ``force``, ``moment_force``, ``alpha``, ``D_bar``,
    ``symmetric``). Edge-moment loads (external force, few boundary facets) stay on the UFL form
    :func:`shell.edge_moment_form`.

    ``n_hat``: one fem.Constant per clamp (the prescribed unit normal, set by the solver through
    ``.value``); read into a (n_clamps, 3) array at each :meth:`force`.

    ``f_clamp`` (None without clamped edges): the clamped-edge terms alone, also contained in
    ``f_b``: the force through which a slope clamp acts on the ply, so that the solver can count
    its work as the clamp's (external) instead of the ply's internal work. Its ghosts are
    reverse-added by the caller, like ``f_b`` (listed by the solver's ghost exchange).
    """

    def __init__(self, ply: PlyDiscretisation, clamp_edges=(), moment_edges=(), alpha=8.0,
                 facet_degree=2, symmetric=True):
        from . import bending as B
        if ply.degree != 2:
            raise ValueError("NumbaBending needs a P2 ply")
        self.ply = ply
        msh = ply.msh
        law = ply.law
        self.alpha = float(alpha)
        self.D_bar = max(B.edge_bending_stiffness(law.D11, law.D22), 2.0 * law.D12)
        self.symmetric = bool(symmetric)
        # M_ref on owned cells, scattered to the ghost cells (their facet moments)
        self.Q = compat.quadrature_space(msh, 2, 3)
        self.M_q = fem.Function(self.Q, name="M_ref")
        n_own = ply.cell_dofs.shape[0]
        qdofs_all = np.ascontiguousarray(compat.cell_dofs(self.Q), dtype=np.int64)
        self._n_own_rows = n_own * qdofs_all.shape[1]
        self._identity = bool(np.array_equal(qdofs_all[:n_own].ravel(),
                                              np.arange(self._n_own_rows)))
        self._qrows = qdofs_all[:n_own].ravel()
        self._M_all = self.M_q.x.array.reshape(-1, 3)
        self._M_owned = self._M_all[:self._n_own_rows]
        # all local cells (owned + ghost): dofs, vertices, second derivatives
        cell_dofs_all = np.ascontiguousarray(compat.cell_dofs(ply.V), dtype=np.int64)
        n_all = cell_dofs_all.shape[0]
        xy_all = msh.geometry.x[:, :2][compat.geometry_cell_nodes(msh)[:n_all]]
        d2_all = reference_second_derivatives(msh, 2, n_all)
        self.d2_owned = np.ascontiguousarray(d2_all[:n_own])
        off, f2c, _, n_own_f = compat.facet_cell_topology(msh)
        nlinks = np.diff(off)[:n_own_f]
        interior = np.flatnonzero(nlinks == 2)
        cells_i = np.stack([f2c[off[interior]], f2c[off[interior] + 1]], axis=1)
        self.interior = BendingFacets(ply, interior, cells_i, cell_dofs_all, d2_all, qdofs_all,
                                      xy_all, facet_degree, 2)
        # clamped edges: the owned tagged facets with one cell (as dolfinx's tagged ds)
        tags = bending_facet_tags(msh, clamp_edges, moment_edges)
        self.n_hat = [fem.Constant(msh, np.array([0.0, 0.0, 1.0])) for _ in clamp_edges]
        self._n_hat = np.zeros((max(1, len(clamp_edges)), 3))
        bf = np.zeros(0, dtype=np.int64)
        bk = np.zeros(0, dtype=np.int64)
        if tags is not None and len(clamp_edges):
            ti = np.asarray(tags.indices, dtype=np.int64)
            tv = np.asarray(tags.values, dtype=np.int64)
            keep = (ti < n_own_f) & (tv >= 1) & (tv <= len(clamp_edges))
            keep[keep] &= np.diff(off)[ti[keep]] == 1
            bf, bk = ti[keep], tv[keep] - 1
        self.clamped = BendingFacets(ply, bf, f2c[off[bf]], cell_dofs_all, d2_all, qdofs_all,
                                     xy_all, facet_degree, 1)
        self.clamp_of_facet = np.ascontiguousarray(bk)
        self._interior_arrays = self.interior.kernel_arrays()
        self.facet_block = facet_block()
        self._clamped_arrays = self.clamped.kernel_arrays()
        self.moment, self.moment_form, f_moment = edge_moment_form(ply, tags, len(moment_edges),
                                                                   facet_degree)
        if f_moment is not None:
            self.f_moment = f_moment
        self.f_b = fem.Function(ply.V, name="bending_force")
        self._f_b = self.f_b.x.array                  # views made once (3 µs each per step)
        self._M_flat = self.M_q.x.array
        # the clamps' count is the same on every rank (their local facets may be none)
        self.f_clamp = fem.Function(ply.V, name="slope_clamp_force") if clamp_edges else None
        self._f_clamp = self.f_clamp.x.array if clamp_edges else None

    @property
    def interior_facet_arrays(self):
        """The interior facets' kernel tables (dofs, grad, pd2, mq, mw) of
        :meth:`BendingFacets.kernel_arrays`, made once: what a loop fused with the bending
        facets (inplane_bending.bending_and_in_plane_facet_forces) reads."""
        return self._interior_arrays

    @property
    def point_moments(self) -> np.ndarray:
        """M_ref at every quadrature point of the local cells, owned and ghost, (n, 3): a view
        of ``M_q``, up to date on the ghosts once ``M_q`` has been scattered forward."""
        return self._M_all

    def set_moments(self, M: np.ndarray) -> None:
        """Per-point M_ref (n_owned_cells n_q, 3), cell → point order; ghost cells by scatter."""
        self.store_moments(M)
        compat.scatter_forward(self.M_q)

    def store_moments(self, M: np.ndarray) -> None:
        """:meth:`set_moments` without the ghost cells' update: the caller brings ``M_q`` up to
        date (solver: one halo.ghost_exchange for all plies) before :meth:`add_forces`."""
        self._M_owned = M
        if self._identity:
            self._M_flat[:3 * self._n_own_rows] = M.reshape(-1)
        else:
            self._M_all[self._qrows] = M

    def force(self, cells=True, in_plane=None) -> np.ndarray:
        """The bending force (owned entries summed over processes, as UFLBending); the array.
        ``cells=False``: the cell term is already in ``f_b`` (kernels.shell_forces computed it
        with the moments, in the same pass); only the facet terms are added.

        ``in_plane``: the ply's :class:`inplane_bending.NumbaInPlaneBending` built on these
        interior facets; its facet terms are then added to ``f_b`` in the same facet loop
        (NumbaInPlaneBending.add_facet_forces_with_bending) and its ``energy()`` set to their
        part of Π_g; its own ``force`` is then not called."""
        self.add_forces(cells, in_plane)
        compat.scatter_reverse_add(self.f_b)
        if self.f_clamp is not None:
            compat.scatter_reverse_add(self.f_clamp)
        return self._f_b

    def add_forces(self, cells=True, in_plane=None) -> None:
        """:meth:`force` without the sum over processes: this rank's terms in ``f_b`` (ghost
        entries included); the caller adds the ghosts into their owners afterwards."""
        p = self.ply
        f = self._f_b
        M = self._M_all
        x = p.x
        if cells:
            f[:] = 0.0
            bending_cell_forces(x, p.cell_dofs, p.dNdX, self.d2_owned, p.wdet, self._M_owned, f)
        fi = self.interior
        dofs, grad, pd2, mq, mw = self._interior_arrays
        sym = 0.5 if self.symmetric else 0.0
        if in_plane is None:
            interior_facet_forces(x, dofs, grad, pd2, mq, mw, fi.nu, fi.w, fi.h, M,
                                  self.alpha, self.D_bar, sym, f, self.facet_block)
        else:
            in_plane.add_facet_forces_with_bending(self, sym, f)
        if self._f_clamp is not None:
            # the clamped-edge terms into their own array, then into f_b
            fcl = self._f_clamp
            fcl[:] = 0.0
            if self.clamp_of_facet.size:
                for k, nh in enumerate(self.n_hat):
                    self._n_hat[k] = nh.value
                fc = self.clamped
                dofs, grad, pd2, mq, mw = self._clamped_arrays
                clamped_facet_forces(x, dofs, grad, pd2, mq, mw, fc.nu, fc.w, fc.h,
                                     self.clamp_of_facet, self._n_hat, M, self.alpha, self.D_bar,
                                     1.0 if self.symmetric else 0.0, fcl)
                f += fcl

    def moment_force(self) -> np.ndarray:
        """External force of the edge moments at their current values (the UFL form)."""
        return _assemble_into(self.f_moment, self.moment_form)
