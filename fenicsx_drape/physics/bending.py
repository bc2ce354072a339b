r"""Independent bending of a ply: P2 C0 interior-penalty Kirchhoff–Love forms (docs/method.md §4b).

Kinematics (docs/method.md §2), on the flat 2D reference mesh (straight triangles) with the P2 position
x(X) (3 components), F = ∂x/∂X = [x,1 x,2]:

    n = x,1 × x,2 / |x,1 × x,2|,            κ_αβ = n · x,αβ − κ⁰_αβ      (cell quadrature points).

n does not depend on the orientation of a cell (derivatives are taken in the global X axes), so
n is one continuous field for a conforming x; a flat ply at z = const has n = e_z, κ = 0.

Kink angle across an interior facet F (dS). ν⁰ = reference unit facet normal, ν⁰⁺ the one
pointing out of the '+' cell; τ⁰ = e_z × ν⁰⁺ the reference edge tangent (2D, ν⁰ turned +90°);
t = F τ⁰ / |F τ⁰| the current edge tangent (the same from both sides: x is C0, so its tangential
derivative along the edge is single-valued). With n± the normals of the two sides

    s = (n⁺ × n⁻) · t,   c = n⁺ · n⁻,   θ = atan2(s, c) = 2 atan(s / (1 + c))   (|θ| < π).

Both n± are ⊥ t, so s² + c² = 1 and the half-angle form equals atan2 (it avoids atan_2, whose
name differs between UFL versions, and is smooth for ufl.derivative). Sign convention: swapping
'+' and '−' flips both n⁺ × n⁻ and τ⁰, so θ does not depend on which side dolfinx calls '+'.
Linearised about a flat ply (x = X + w e_z) θ = (∇w⁺ − ∇w⁻)·ν⁰⁺ = [[∂w/∂ν]], the slope jump of
C0-IP theory (Brenner), which is *minus* the concentrated curvature of the kink in the sign of κ
(θ < 0 where the slope grows across the edge in the direction of ν⁰⁺, i.e. where κ > 0 would
be smeared). Hence the consistency term carries a minus sign:

    δW_b = ∫_T M_ref : δκ dA₀ − ∫_F {M_νν} δθ ds₀ + ∫_F (α D̄ / h_F) θ δθ ds₀        (incomplete IP)

with {M_νν} = ½(ν⁰·M⁺·ν⁰ + ν⁰·M⁻·ν⁰) (M_ref components in the reference axes) and δκ, δθ the
Gateaux derivatives of κ(x), θ(x) in the direction v (ufl.derivative). θ is zero for a smooth
surface and unchanged by any rigid motion of x (n±, t rotate together): it is objective.

Clamped edges (ds, tagged facets): the same two facet terms with the kink between the cell's n
and the prescribed unit normal n̂ (the cell is '+', the clamp plays '−'):
θ_b = 2 atan(s_b / (1 + c_b)), s_b = (n × n̂)·t, c_b = n·n̂, t from the outward ν⁰; linearised
θ_b = ∇w·ν⁰ − (prescribed slope). Free edges get no facet term.

Moments: M_ref (per reference area, work conjugate of κ, docs/method.md §3 step 5) lives in a degree-2
quadrature space with 3 components (M11, M22, M12), exactly like S in the membrane term. Quadrature
functions cannot be used in dS integrals, so {M_νν} is taken from a *facet moment* field: a
3-component DG0 or DG1 field (M11, M22, M12) per cell, restricted to both sides in the form (a
single scalar per facet cannot serve: ν differs per facet of a cell; a Crouzeix–Raviart
field is linear and discontinuous along the edge, not one value per facet). `FacetMoment`
fills it from the quadrature values (DG0: cell mean; DG1: the linear field through the three
quadrature points, which reproduces M_ref exactly where it is known). For the linearised plate
and other checks, UFL expressions of x may be passed in place of both fields.

Quadrature: the cell integral uses the degree of the quadrature space (2), the facet integrals
a fixed degree (default 2: exact for the linearised P2 terms); both are always set explicitly
(the rule always set explicitly; the estimated degree of the nonlinear θ would be huge).

Strain inconsistency (documented, accepted for nearly inextensible fabrics): the facet terms use
reference lengths and the reference co-normal, the exact work of a kink uses current ones; they
differ by the membrane strain (≤ 1e-3 for G1151).

The fast path: hand-written numba loops for the bending internal force, of which
:class:`UFLBending` (the forms above assembled by dolfinx) stays the definition.

The virtual work assembled (the forms above plus the symmetrising term of UFLBending), with v the virtual displacement:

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
:func:`geometry.half_angle`), and a last pass adds each side's points into a local force scattered once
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
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.model.discretisation import (PlyDiscretisation, reference_second_derivatives,
                                                shortest_edge, triangle_shape)
from fenicsx_drape.physics.geometry import (cell_second_derivatives, cross, dot, half_angle,
                                            node_positions, projected_second_derivative,
                                            side_frame, tangent_gradients, unit)
from fenicsx_drape.physics.material import FabricLaw
from fenicsx_drape.physics.term import INTERNAL, Term, assemble_into

#: Measured λ_max ℓ⁴ ρ_A / D̄ of the linearised bending operator (K w = λ M w, HRZ-lumped P2
#: mass) at α = 8, h_F = edge length, ℓ = the mesh's shortest edge; λ_max ∝ α for α ≥ 4.
#: 0° aligned lattice 4.46e3 / 4.56e3 / 4.59e3 (h = 1/8, 1/16, 1/32, = leg); unstructured gmsh
#: 2.6e3–2.9e3; 45° diamond lattice 2.9e3; 30° cut lattice 1.7e3. (docs/method.md §4a's "2.5e4 with
#: ℓ = h" is 5× high on the 0° lattice and too low on cut lattices: 6.7e4 with ℓ = spacing at 30°.)
LAMBDA_MAX_H4 = 4.6e3


# --- kinematics -------------------------------------------------------------------------------

def _mesh(x):
    """The dolfinx mesh of a Function (``function_space.mesh`` on 0.5.2 and 0.9)."""
    return x.function_space.mesh


def cell_normal(x):
    """Unit normal n = x,1 × x,2 / |x,1 × x,2| (UFL 3-vector)."""
    F = ufl.grad(x)
    a1 = ufl.as_vector([F[0, 0], F[1, 0], F[2, 0]])
    a2 = ufl.as_vector([F[0, 1], F[1, 1], F[2, 1]])
    c = ufl.cross(a1, a2)
    return c / ufl.sqrt(ufl.dot(c, c))


def curvature(x, kappa0=None):
    """κ_αβ = n · x,αβ − κ⁰_αβ as a UFL 2x2 matrix (κ⁰ = 0 for a flat ply).

    ``kappa0``: None, a UFL 2x2 expression, or a 3-vector (κ⁰11, κ⁰22, κ⁰12).
    """
    n = cell_normal(x)
    H = ufl.grad(ufl.grad(x))            # (3, 2, 2), constant per straight P2 cell if linear
    i = ufl.Index()
    k = ufl.as_matrix([[n[i] * H[i, a, b] for b in range(2)] for a in range(2)])
    if kappa0 is not None:
        k = k - moment_tensor(kappa0)
    return k


def moment_tensor(m):
    """A symmetric 2x2 UFL matrix from a 3-vector (m11, m22, m12), or m itself if 2x2."""
    if len(ufl.shape(m)) == 2:
        return m
    return ufl.as_matrix([[m[0], m[2]], [m[2], m[1]]])


def _half_angle(s, c):
    # atan2(s, c) for s² + c² = 1, |angle| < π
    return 2.0 * ufl.atan(s / (1.0 + c))


def kink_angle(x):
    """θ on interior facets (a restricted expression, use in dS): see the module docstring."""
    msh = _mesh(x)
    nu = ufl.FacetNormal(msh)("+")
    tau = ufl.as_vector([-nu[1], nu[0]])
    t = ufl.dot(ufl.grad(x)("+"), tau)
    t = t / ufl.sqrt(ufl.dot(t, t))
    n = cell_normal(x)
    npl, nmi = n("+"), n("-")
    return _half_angle(ufl.dot(ufl.cross(npl, nmi), t), ufl.dot(npl, nmi))


def clamp_kink_angle(x, n_hat):
    """θ_b on boundary facets (use in ds) against the prescribed unit normal ``n_hat``
    (UFL 3-vector, e.g. ``ufl.as_vector([0, 0, 1])`` or a Constant)."""
    msh = _mesh(x)
    nu = ufl.FacetNormal(msh)
    tau = ufl.as_vector([-nu[1], nu[0]])
    t = ufl.dot(ufl.grad(x), tau)
    t = t / ufl.sqrt(ufl.dot(t, t))
    n = cell_normal(x)
    nh = ufl.as_vector([n_hat[0], n_hat[1], n_hat[2]])
    return _half_angle(ufl.dot(ufl.cross(n, nh), t), ufl.dot(n, nh))


def _is_uniform(q):
    """True for Python numbers and Constants (no restriction needed in dS)."""
    return isinstance(q, (int, float)) or isinstance(q, (fem.Constant, ufl.constantvalue.ConstantValue))


def _nn(m, nu):
    M = moment_tensor(m)
    return ufl.dot(nu, ufl.dot(M, nu))


# --- the virtual work -------------------------------------------------------------------------

def bending_virtual_work(x, v, M_ref_q, M_facet, D_bar, alpha=8.0, h_F=None, clamped=None,
                         n_clamp=None, kappa0=None, degree=2, facet_degree=2):
    r"""δW_b = ∫ M_ref : δκ dA₀ − ∫_F {M_νν} δθ ds₀ + ∫_F (α D̄/h_F) θ δθ ds₀ (+ clamped edges).

    x: P2 position Function (3 components); v: test function (or any direction) in its space;
    M_ref_q: (M11, M22, M12) per reference area — a quadrature Function
    (compat.quadrature_space(msh, 2, 3)) or a UFL expression; M_facet: the facet moment field —
    a 3-component DG0/DG1 Function (M11, M22, M12) (see `FacetMoment`), a UFL expression, or a
    scalar field already holding M_νν; D_bar: bending stiffness across edges (number, Constant or
    a DG0 field, averaged in dS); alpha: penalty factor (docs/method.md §4: 8); h_F: facet size
    (default: the edge length, ufl.FacetArea); clamped: None, or (facet MeshTags, id) — see
    `facet_tags`; n_clamp: prescribed unit normal on clamped edges (default e_z);
    kappa0: reference curvature (None = flat); degree: quadrature degree of the cell term (must
    be that of M_ref's quadrature space); facet_degree: facet quadrature degree.
    Returns a UFL form, linear in v.
    """
    msh = _mesh(x)
    md = {"quadrature_degree": degree, "quadrature_rule": "default"}
    mdf = {"quadrature_degree": facet_degree}
    dx = ufl.dx(domain=msh, metadata=md)
    dS = ufl.dS(domain=msh, metadata=mdf)
    h = ufl.FacetArea(msh) if h_F is None else h_F

    kappa = curvature(x, kappa0)
    dkappa = ufl.derivative(kappa, x, v)
    M = moment_tensor(M_ref_q)
    form = ufl.inner(M, dkappa) * dx

    theta = kink_angle(x)
    dtheta = ufl.derivative(theta, x, v)
    nu = ufl.FacetNormal(msh)
    scalar_facet = len(ufl.shape(M_facet)) == 0
    if scalar_facet:
        Mnn = ufl.avg(M_facet)
    else:
        Mnn = 0.5 * (_nn(M_facet("+"), nu("+")) + _nn(M_facet("-"), nu("+")))
    Dm = D_bar if _is_uniform(D_bar) else ufl.avg(D_bar)
    hm = h("+") if h_F is None else (h if _is_uniform(h) else ufl.avg(h))
    form += (-Mnn + alpha * Dm / hm * theta) * dtheta * dS

    if clamped is not None:
        tags, tag_id = clamped
        ds = ufl.ds(domain=msh, subdomain_data=tags, subdomain_id=tag_id, metadata=mdf)
        nh = ufl.as_vector([0.0, 0.0, 1.0]) if n_clamp is None else n_clamp
        theta_b = clamp_kink_angle(x, nh)
        dtheta_b = ufl.derivative(theta_b, x, v)
        Mnn_b = M_facet if scalar_facet else _nn(M_facet, nu)
        form += (-Mnn_b + alpha * D_bar / h * theta_b) * dtheta_b * ds
    return form


def edge_bending_stiffness(D11, D22):
    """D̄ for the penalty: the larger fibre bending stiffness (a safe bound for every edge
    direction; the penalty only needs to dominate the moment-curvature stiffness)."""
    return max(float(D11), float(D22))


def facet_tags(msh, facets, value=1):
    """MeshTags of the given local facet indices (e.g. clamped edges), all with ``value``."""
    facets = np.unique(np.asarray(facets, dtype=np.int32))
    return dmesh.meshtags(msh, msh.topology.dim - 1, facets, np.full(facets.size, value, np.int32))


# --- facet moment field ------------------------------------------------------------------------

def facet_moment_space(msh, degree=1):
    """3-component DG space of degree 0 or 1 for the facet moment field (M11, M22, M12)."""
    return compat.dg_space(msh, degree, 3)


class FacetMoment:
    """The {M_νν} carrier: fills a DG0/DG1 3-component field from per-point M_ref.

    ``M_points``: (n_owned_cells · n_q, 3) in cell → point order (as the kernel writes S), on
    the degree-``qdegree`` default rule. DG0 takes the weighted cell mean; DG1 the linear field
    through the 3 points of the degree-2 rule (exact at those points). Ghost cells are filled by
    a forward scatter (their DG dofs are owned by the cell's owner).
    """

    def __init__(self, msh, degree=1, qdegree=2):
        self.W = facet_moment_space(msh, degree)
        self.fn = fem.Function(self.W, name="facet_moment")
        self.n_cells = compat.num_owned_cells(msh)
        self.dofs = compat.cell_dofs(self.W)[:self.n_cells]
        pts, wts = compat.quadrature_rule(qdegree)
        if degree == 0:
            self.A = (wts / wts.sum())[None, :]                  # (1, n_q)
        elif degree == 1:
            P = compat.lagrange_tabulate(1, pts, 0)[0]           # (n_q, 3): φ_j(p_q)
            if P.shape[0] != 3:
                raise ValueError("DG1 facet moments need a 3-point cell rule (degree 2)")
            self.A = np.linalg.inv(P)                            # dof_j = Σ_q A_jq M_q
        else:
            raise ValueError("facet moment degree must be 0 or 1")
        self.n_q = pts.shape[0]

    def set(self, M_points: np.ndarray) -> None:
        Mq = np.asarray(M_points).reshape(self.n_cells, self.n_q, 3)
        vals = np.einsum("jq,cqk->cjk", self.A, Mq)
        arr = self.fn.x.array.reshape(-1, 3)
        arr[self.dofs.reshape(-1)] = vals.reshape(-1, 3)
        compat.scatter_forward(self.fn)


def bending_time_step(D_bar, rho_A, l_min, alpha=8.0, safety=0.9, constant=LAMBDA_MAX_H4):
    """Δt_b = safety · 2/√λ_max, λ_max = constant · (α/8) · D̄ / (ρ_A ℓ_min⁴), ℓ_min the
    shortest edge of the ply mesh (an estimate from the measurements above: check it against
    `bending_eigenvalue_max` or a power iteration on a new kind of mesh)."""
    lam = constant * (alpha / 8.0) * D_bar / (rho_A * l_min ** 4)
    return safety * 2.0 / np.sqrt(lam)


# --- bending: the UFL cell + facet forms (docs/method.md §4b) -------------------------------------------

class UFLBending:
    """Bending internal force of a P2 ply, assembled by dolfinx from the forms of
    :mod:`fenicsx_drape.physics.bending` with M_ref from the kernel.

    δW_b = ∫ M_ref : δκ dA₀ − ∫_F {M_νν} δθ ds₀ + ∫_F (α D̄/h_F) θ δθ ds₀ on interior edges,
    plus the same two terms on every clamped edge against the clamp's prescribed unit normal
    n̂(t) (a Constant per clamp, updated by the solver: the clamp's rotation applied to e_z);
    free edges get nothing. M_ref goes into a degree-2 quadrature function (cell term) and a DG1
    facet moment field (exact at the 3 points; dS and ds terms).

    Symmetrised (``symmetric=True``, the default): the incomplete form alone is non-symmetric,
    and in *explicit dynamics* its complex eigenvalue pairs λ = a ± ib grow at the rate
    b/(2√a): measured on the 150×25 mm G1151 cantilever, h = 10 mm, 130 1/s at ω ≈ 4e4 rad/s,
    far above what a mass-proportional damping near the lowest mode removes (flutter: the
    internal force pumped energy in, W_bending < 0). So each penalised edge also gets
    −∫ {ν·D⁰[δκ]·ν} θ ds with D⁰ the law's tangent at the reference (:func:`reference_moment`):
    the adjoint of the consistency term, which makes the operator symmetric about the flat ply
    (the kernel's M linearises to D⁰ there). It is consistent (θ = 0 for a smooth surface),
    objective (δκ and θ are) and costs one more facet integrand; docs/method.md §4a measured the
    symmetric form converging at O(h²) as well.

    ``clamp_edges``: list of facet index arrays (local, boundary facets whose nodes are all in
    the clamp), one per clamp; ``moment_edges``: list of facet arrays of edge-moment loads, whose
    external virtual work is δW_m = m ∫ δφ ds₀ (see :func:`edge_rotation_variation`; the value
    of m is a Constant per load in ``self.moment``, set by the solver). ``f_clamp`` (None
    without clamped edges): the clamped-edge terms alone, also contained in ``f_b``, the force
    through which the slope clamps act (the solver counts its work as the clamps').

    Cost: a dolfinx assembly of the cell, dS and ds forms per step, ≈ 2–4 µs per cell
    (benchmarks/bending_cost.py). The solver's default is the same force from the numba loops of
    :class:`NumbaBending` (equal to ≤ 1e-11 relative,
    tests/test_bending_numba.py, ≈ 4–7× faster); this class stays the definition, selected by
    ``solver.bending_assembly = "ufl"``.
    """

    def __init__(self, ply: PlyDiscretisation, clamp_edges=(), moment_edges=(), alpha=8.0,
                 facet_degree=2, symmetric=True):
        self.ply = ply
        msh = ply.msh
        law = ply.law
        self.alpha = float(alpha)
        self.D_bar = max(edge_bending_stiffness(law.D11, law.D22), 2.0 * law.D12)
        self.Q = compat.quadrature_space(msh, 2, 3)
        self.M_q = fem.Function(self.Q, name="M_ref")
        self.facet_moment = FacetMoment(msh, degree=1, qdegree=2)
        n_cells = ply.cell_dofs.shape[0]
        self.qdofs = compat.cell_dofs(self.Q)[:n_cells]
        x = ply.x_fn
        v = ufl.TestFunction(ply.V)
        form = bending_virtual_work(x, v, self.M_q, self.facet_moment.fn, self.D_bar,
                                      alpha=self.alpha, facet_degree=facet_degree)
        # symmetrising term (see the class docstring): −∫ {ν·D⁰[δκ]·ν} θ on every penalised edge
        self.symmetric = bool(symmetric)
        dkappa = ufl.derivative(curvature(x), x, v)
        nu = ufl.FacetNormal(msh)
        if self.symmetric:
            mdS = {"quadrature_degree": facet_degree}
            dS = ufl.dS(domain=msh, metadata=mdS)
            th = kink_angle(x)
            Ml_p = _nn(reference_moment(dkappa("+"), law, ply.a1, ply.a2), nu("+"))
            Ml_m = _nn(reference_moment(dkappa("-"), law, ply.a1, ply.a2), nu("+"))
            form += -0.5 * (Ml_p + Ml_m) * th * dS
        tags = bending_facet_tags(msh, clamp_edges, moment_edges)
        self.n_hat = []
        clamp = None                     # the clamped-edge terms, a form of their own (f_clamp)
        if tags is not None:
            mdf = {"quadrature_degree": facet_degree}
            h = ufl.FacetArea(msh)
            for k in range(len(clamp_edges)):
                nh = fem.Constant(msh, np.array([0.0, 0.0, 1.0]))
                self.n_hat.append(nh)
                ds = ufl.ds(domain=msh, subdomain_data=tags, subdomain_id=k + 1, metadata=mdf)
                th = clamp_kink_angle(x, nh)
                dth = ufl.derivative(th, x, v)
                Mnn = _nn(self.facet_moment.fn, nu)
                term = (-Mnn + self.alpha * self.D_bar / h * th) * dth * ds
                if self.symmetric:
                    term += -_nn(reference_moment(dkappa, law, ply.a1, ply.a2), nu) * th * ds
                clamp = term if clamp is None else clamp + term
        self.moment, self.moment_form, f_moment = edge_moment_form(ply, tags, len(moment_edges),
                                                                   facet_degree)
        if f_moment is not None:
            self.f_moment = f_moment
        self.form = fem.form(form)        # all but the clamped edges
        self.f_b = fem.Function(ply.V, name="bending_force")
        self.f_clamp = None
        if clamp is not None:
            self.clamp_form = fem.form(clamp)
            self.f_clamp = fem.Function(ply.V, name="slope_clamp_force")

    def set_moments(self, M: np.ndarray) -> None:
        """Write per-point M_ref (n_cells n_q, 3), cell → point order, into both carriers."""
        arr = self.M_q.x.array.reshape(-1, 3)
        arr[self.qdofs.reshape(-1)] = M
        compat.scatter_forward(self.M_q)
        self.facet_moment.set(M)

    def force(self) -> np.ndarray:
        """Assemble the bending force (owned entries summed over processes); returns the array.
        With clamped edges their terms are assembled into ``f_clamp`` and added to ``f_b``."""
        f = assemble_into(self.f_b, self.form)
        if self.f_clamp is not None:
            f += assemble_into(self.f_clamp, self.clamp_form)
        return f

    def moment_force(self) -> np.ndarray:
        """External force of the edge moments at their current values (zeros if none)."""
        return assemble_into(self.f_moment, self.moment_form)


def bending_facet_tags(msh, clamp_edges=(), moment_edges=()):
    """MeshTags of the bending boundary facets: clamp k → k + 1, edge moment j → 1000 + j; a
    facet listed twice keeps its first tag (clamps before moments). None if there are none.
    Shared by :class:`UFLBending` and :class:`NumbaBending` (same facet sets)."""
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim - 1, tdim)
    ids, vals = [], []
    for k, fac in enumerate(clamp_edges):
        ids.append(np.asarray(fac, dtype=np.int32))
        vals.append(np.full(len(fac), k + 1, dtype=np.int32))
    for j, fac in enumerate(moment_edges):
        ids.append(np.asarray(fac, dtype=np.int32))
        vals.append(np.full(len(fac), 1000 + j, dtype=np.int32))
    if not ids:
        return None
    allf = np.concatenate(ids)
    allv = np.concatenate(vals)
    allf, first = np.unique(allf, return_index=True)        # a facet keeps its first tag
    return dmesh.meshtags(msh, tdim - 1, allf, allv[first])


def edge_moment_form(ply: PlyDiscretisation, tags, n_moments: int, facet_degree=2):
    """External virtual work of the edge-moment loads, δW_m = Σ_j m_j ∫_{Γ_j} δφ ds₀
    (:func:`edge_rotation_variation`; facets tagged 1000 + j by :func:`bending_facet_tags`).

    Returns (list of the m_j Constants, compiled form or None, force Function or None)."""
    if tags is None or n_moments == 0:
        return [], None, None
    msh = ply.msh
    x = ply.x_fn
    v = ufl.TestFunction(ply.V)
    mdf = {"quadrature_degree": facet_degree}
    moments = []
    mform = None
    for j in range(n_moments):
        m = fem.Constant(msh, 0.0)
        moments.append(m)
        ds = ufl.ds(domain=msh, subdomain_data=tags, subdomain_id=1000 + j, metadata=mdf)
        term = m * edge_rotation_variation(x, v) * ds
        mform = term if mform is None else mform + term
    return moments, fem.form(mform), fem.Function(ply.V)


def reference_moment(kappa, law: FabricLaw, a1, a2):
    """D⁰[κ]: the moment law's tangent at the reference (U = I, fibre frames = a1⁰, a2⁰) as a
    UFL 2x2 matrix: in the fibre basis M = [[D11 χ11, 2 D12 χ12], [2 D12 χ12, D22 χ22]],
    χ_αβ = a_α·κ·a_β (the law of docs/method.md §3 at γ = 0)."""
    A1 = ufl.as_vector([float(a1[0]), float(a1[1])])
    A2 = ufl.as_vector([float(a2[0]), float(a2[1])])
    c11 = ufl.dot(A1, ufl.dot(kappa, A1))
    c22 = ufl.dot(A2, ufl.dot(kappa, A2))
    c12 = ufl.dot(A1, ufl.dot(kappa, A2))
    return (law.D11 * c11 * ufl.outer(A1, A1) + law.D22 * c22 * ufl.outer(A2, A2)
            + 2.0 * law.D12 * c12 * (ufl.outer(A1, A2) + ufl.outer(A2, A1)))


def edge_rotation_variation(x, v):
    r"""δφ = −(n × δn)·t on a boundary edge: the virtual rotation of the normal about the edge
    tangent t = F τ⁰/|F τ⁰| (τ⁰ = e_z × ν⁰, ν⁰ the outward reference co-normal), signed so that
    φ > 0 turns the edge towards the +n side (a positive edge moment m rolls the ply up, towards
    its reference normal). An edge moment per unit reference length m then does the virtual work
    δW_m = ∫ m δφ ds₀, exactly the work-conjugate of a follower moment about the edge; for a
    strip bent in its plane φ is the total slope angle and W = m φ L_edge (conservative).
    """
    msh = x.function_space.mesh
    nu = ufl.FacetNormal(msh)
    tau = ufl.as_vector([-nu[1], nu[0]])
    t = ufl.dot(ufl.grad(x), tau)
    t = t / ufl.sqrt(ufl.dot(t, t))
    n = cell_normal(x)
    dn = ufl.derivative(n, x, v)
    return -ufl.dot(ufl.cross(n, dn), t)


def bending_stable_time_step(ply: PlyDiscretisation, comm, alpha=8.0) -> dict:
    """Critical step of the bending operator (docs/method.md §4a): Δt_b = 2/√λ_max with
    λ_max = LAMBDA_MAX_H4 (α/8) D̄ / (ρ_A ℓ_min⁴), ℓ_min the shortest cell edge of the ply,
    ρ_A after mass scaling (:func:`bending_time_step`, measured constant 4.6e3: the largest
    over the mesh kinds measured there)."""
    law = ply.law
    D_bar = max(edge_bending_stiffness(law.D11, law.D22), 2.0 * law.D12)
    l_min = shortest_edge(ply, comm)
    crit = bending_time_step(D_bar, ply.areal_density * ply.mass_scaling, l_min, alpha,
                               safety=1.0)
    return {"critical": float(crit), "min_edge": l_min, "D_bar": D_bar}


def bending_step_factor(ply: PlyDiscretisation, comm) -> tuple:
    """(f, h/h₀ of the cell that sets it, its reference centroid (x, y)): the critical bending
    step of the deformed ply over that of the reference (:func:`bending_stable_time_step`),

        f = min_c (ℓ_c / ℓ_min)² h_c / h₀_c,

    with ℓ_c the shortest reference edge of cell c (ℓ_min over the ply: the reference step goes
    as ℓ_min²) and h_c/h₀_c the shortest altitude of the triangle of its vertices now (3D
    positions) over the same at the reference. Shear thins the cells across the yarns: on a
    lattice sheared by γ, h/h₀ = √(1 − sin γ) (one_way diagonals). The measured highest
    frequency of a sheared, stress-free bending ply (dense tangent of the solver's own force,
    tests/test_stability.py) follows Δt_crit ∝ h/h₀ from 20° to 55°, on both diagonal kinds and
    with the lattice at 0° and 45°. f = 1 at the reference."""
    nc = ply.cell_dofs.shape[0]
    l_c = np.zeros(0)
    ratio = np.zeros(0)
    if nc:
        corner = ply.cell_dofs[:, :3]
        X0 = ply.X.reshape(-1, 3)[corner]
        h, _ = triangle_shape(ply.x.reshape(-1, 3)[corner])
        h0, l_c = triangle_shape(X0)
        ratio = h / h0
    l_min = comm.allreduce(float(l_c.min()) if nc else np.inf, op=MPI.MIN)
    f = (l_c / l_min) ** 2 * ratio
    k = int(np.argmin(f)) if nc else -1
    mine = ((float(f[k]), float(ratio[k]), *X0[k, :, :2].mean(axis=0).tolist()) if nc
            else (np.inf, 1.0, 0.0, 0.0))
    best = comm.allreduce(mine, op=MPI.MIN)
    return best[0], best[1], (best[2], best[3])



# --- the fast path (numba) -----------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _normal_variation_terms(a1, a2, n, inv_c, gn_, b1, b2, B):
    """(r₁, r₂, B n) such that f_i += r₁ φ_i,1 + r₂ φ_i,2 + (P:∇∇φ_i) B n is the force of
    ĝ·δn + b₁·δa₁ + b₂·δa₂ + B n·δ(P:∇∇x): r₁ = a₂ × h + b₁, r₂ = h × a₁ + b₂,
    h = (ĝ − (ĝ·n) n)/|c| (module docstring)."""
    gn = dot(gn_, n)
    h = ((gn_[0] - gn * n[0]) * inv_c, (gn_[1] - gn * n[1]) * inv_c, (gn_[2] - gn * n[2]) * inv_c)
    r1 = cross(a2, h)
    r2 = cross(h, a1)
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



@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def normal_moment(M, mq, r, mw, g, nu0, nu1):
    """M_νν = ν·M·ν of the DG1 facet moment at a facet point: Σ_k mw[g, k] M[mq[r, k]]."""
    m = 0.0
    for k in range(mq.shape[1]):
        j = mq[r, k]
        m += mw[g, k] * (M[j, 0] * nu0 * nu0 + M[j, 1] * nu1 * nu1 + 2.0 * M[j, 2] * nu0 * nu1)
    return m


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _row_normal_moments(M, mq, r, nu0, nu1):
    """ν·M_j·ν of the three DG1 rows j = mq[r, k] (k = 0, 1, 2) of facet side r: the facet
    point's M_νν is then Σ_k mw[g, k] (ν·M_j·ν), as in :func:`normal_moment`, with the rows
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
            a1, a2, n, inv_c = side_frame(xs, dNdX[c], q)
            # w H_M and its normal projection h = (H − (H·n) n)/|c|
            g0 = m11 * h00 + m22 * h01 + 2.0 * m12 * h02
            g1 = m11 * h10 + m22 * h11 + 2.0 * m12 * h12
            g2 = m11 * h20 + m22 * h21 + 2.0 * m12 * h22
            gn = g0 * n[0] + g1 * n[1] + g2 * n[2]
            hv = ((g0 - gn * n[0]) * inv_c, (g1 - gn * n[1]) * inv_c, (g2 - gn * n[2]) * inv_c)
            r1 = cross(a2, hv)
            r2 = cross(hv, a1)
            for i in range(6):
                d = 3 * cell_dofs[c, i]
                gx = dNdX[c, q, i, 0]
                gy = dNdX[c, q, i, 1]
                pp = m11 * d2NdX2[c, i, 0] + m22 * d2NdX2[c, i, 1] + 2.0 * m12 * d2NdX2[c, i, 2]
                f[d] += r1[0] * gx + r2[0] * gy + pp * n[0]
                f[d + 1] += r1[1] * gx + r2[1] * gy + pp * n[1]
                f[d + 2] += r1[2] * gx + r2[2] * gy + pp * n[2]


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def point_kink_angle(a1p, a2p, npl, nmi, tau0, tau1):
    """The kink angle across an interior facet at one point (module docstring), from the '+'
    side's tangents a₁⁺, a₂⁺, both unit normals and τ = (τ₀, τ₁) (a clamped edge: n⁻ = n̂,
    the clamp's normal, and the '−' results unused): the tuple
    (θ, θ_s, θ_c, t, 1/|t̃|, n⁺ × n⁻) that :func:`kink_force_terms` takes."""
    t, itt = unit((tau0 * a1p[0] + tau1 * a2p[0], tau0 * a1p[1] + tau1 * a2p[1],
                    tau0 * a1p[2] + tau1 * a2p[2]))
    nxn = cross(npl, nmi)
    th, th_s, th_c = half_angle(dot(nxn, t), dot(npl, nmi))
    return th, th_s, th_c, t, itt, nxn


@numba.njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def kink_force_terms(kink, npl, nmi, tau0, tau1, A, B, Hp, Hm):
    """Coefficients of the force of A δθ + B (P:δκ⁺ + P:δκ⁻) at an interior facet point, with
    ``kink`` from :func:`point_kink_angle`: (ĝ⁺, b₁⁺, b₂⁺, ĝ⁻), ĝ± = A g± + B H± the
    normal-variation vectors of the two sides and b₁⁺ = τ₀ k, b₂⁺ = τ₁ k the '+' tangent's
    (f_i += b₁ φ_i,1 + b₂ φ_i,2 on '+'; :func:`_add_normal_variation` takes them)."""
    _, th_s, th_c, t, itt, nxn = kink
    # '+' side: A g⁺ + B H⁺, g⁺ = θ_s (n⁻ × t) + θ_c n⁻, plus the tangent's A k·δt̃
    u = cross(nmi, t)
    gvp = (A * (th_s * u[0] + th_c * nmi[0]) + B * Hp[0],
           A * (th_s * u[1] + th_c * nmi[1]) + B * Hp[1],
           A * (th_s * u[2] + th_c * nmi[2]) + B * Hp[2])
    at = A * th_s * itt
    gtt = dot(nxn, t)
    k = (at * (nxn[0] - gtt * t[0]), at * (nxn[1] - gtt * t[1]), at * (nxn[2] - gtt * t[2]))
    # '−' side: A g⁻ + B H⁻, g⁻ = θ_s (t × n⁺) + θ_c n⁺
    u = cross(t, npl)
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
    (:func:`point_kink_angle`), A = w(−{M_νν} + α D̄/h_F θ), B = −sym·w θ, the normal-variation
    vectors (:func:`kink_force_terms`) and each side's (r₁, r₂, B n) into the out rows.
    Every quantity of a point at a fixed offset of one array, the helpers inlined and θ without
    libm (:func:`half_angle`): LLVM vectorises the loop across the points."""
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
        npl, icp = unit(cross(a1p, a2p))
        nmi, icm = unit(cross(a1m, a2m))
        kink = point_kink_angle(a1p, a2p, npl, nmi, tau0, tau1)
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
                Hp = projected_second_derivative(xp, rp, fpd2)
                Hm = projected_second_derivative(xm, rm, fpd2)
            pen_h = pen / fh[e]
            mp0, mp1, mp2 = _row_normal_moments(M, fmq, rp, nu0, nu1)
            mm0, mm1, mm2 = _row_normal_moments(M, fmq, rm, nu0, nu1)
            for q in range(n_fq):
                j = (e - e0) * n_fq + q
                gp = rp * n_fq + q
                gm = rm * n_fq + q
                a1p, a2p = tangent_gradients(xp, fgrad, gp)
                a1m, a2m = tangent_gradients(xm, fgrad, gm)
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
            H = projected_second_derivative(xs, e, bpd2)
        for q in range(n_fq):
            g = e * n_fq + q
            a1, a2, n, ic = side_frame(xs, bgrad, g)
            # the kink against n̂: the interior formulas with n⁻ = n̂ (module docstring)
            kink = point_kink_angle(a1, a2, n, nh, tau0, tau1)
            th = kink[0]
            Mnn = normal_moment(M, bmq, e, bmw, g, nu0, nu1)
            w = bw[e, q]
            A = w * (-Mnn + pen / bh[e] * th)
            B = -sym * w * th
            gv, b1, b2, _ = kink_force_terms(kink, n, nh, tau0, tau1, A, B, H, H)
            _add_normal_variation(f, bdofs, e, bgrad, g, bpd2, a1, a2, n, ic, gv, b1, b2, B)


# --- precomputed facet data (numpy, once) -------------------------------------------------------

def reference_moment_projector(nu, law, a1, a2) -> np.ndarray:
    r"""P with P : K = ν·D⁰[K]·ν for every symmetric K (the symmetrising term), as (P11, P22, P12).

    D⁰[K] = D11 χ11 A₁⊗A₁ + D22 χ22 A₂⊗A₂ + 2 D12 χ12 (A₁⊗A₂ + A₂⊗A₁), χ_αβ = A_α·K·A_β
    (:func:`reference_moment`), so with p_α = A_α·ν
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
    and attributes the solver uses as :class:`UFLBending` (``f_b``, ``n_hat``,
    ``moment``, ``set_moments``, ``force``, ``moment_force``, ``alpha``, ``D_bar``,
    ``symmetric``). Edge-moment loads (external force, few boundary facets) stay on the UFL form
    :func:`edge_moment_form`.

    ``n_hat``: one fem.Constant per clamp (the prescribed unit normal, set by the solver through
    ``.value``); read into a (n_clamps, 3) array at each :meth:`force`.

    ``f_clamp`` (None without clamped edges): the clamped-edge terms alone, also contained in
    ``f_b``: the force through which a slope clamp acts on the ply, so that the solver can count
    its work as the clamp's (external) instead of the ply's internal work. Its ghosts are
    reverse-added by the caller, like ``f_b`` (listed by the solver's ghost exchange).
    """

    def __init__(self, ply: PlyDiscretisation, clamp_edges=(), moment_edges=(), alpha=8.0,
                 facet_degree=2, symmetric=True):
        if ply.degree != 2:
            raise ValueError("NumbaBending needs a P2 ply")
        self.ply = ply
        msh = ply.msh
        law = ply.law
        self.alpha = float(alpha)
        self.D_bar = max(edge_bending_stiffness(law.D11, law.D22), 2.0 * law.D12)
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
        ``cells=False``: the cell term is already in ``f_b`` (membrane.shell_forces computed it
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
        return assemble_into(self.f_moment, self.moment_form)



# --- the term -----------------------------------------------------------------------------------

class BendingTerm(Term):
    """The out-of-plane bending force of a P2 ply (module docstring; a term of
    :mod:`fenicsx_drape.physics.term`): :class:`NumbaBending` (``assembly = "numba"``) or the
    definition :class:`UFLBending` (``"ufl"``) with the moments M_ref of the law.

    Passes (numba): the cell term comes from the membrane term's pass (``fused_cells``: it
    zeroes and fills ``f``) when the tables agree, else from this term's cell pass; the cell
    pass hands M_ref of the owned cells to the facets, whose ghost cells' values are scattered
    forward (``ghosts_forward``); the facet pass adds the interior and clamped-edge terms (and,
    fused, the in-plane yarn facet terms: ``in_plane``); both force Functions are reverse-added
    (``ghosts_reverse``). The UFL variant assembles everything in its facet pass.

    ``clamps``: the slope clamps of the ply, each with its edge facets; their prescribed normals
    n̂(t) follow the clamps' rotation (:meth:`set_time`). The clamped-edge terms alone are
    ``f_clamp``: the force through which the clamps act, whose work is the clamps' (``works``).
    ``moment_edges``: the facets of the edge-moment loads (their form is built with these
    forms' facet tags; the load term :class:`loads.EdgeMomentTerm` sets and assembles it).
    Stable step: :func:`bending_stable_time_step` at the reference, times
    :func:`bending_step_factor` once deformed.
    """

    name = "bending"
    adds_to = INTERNAL
    support_works = ("slope_clamps",)     # the clamped-edge terms: the slope clamps' work

    def __init__(self, state, clamps=(), moment_edges=(), alpha=8.0, assembly="numba"):
        self.state = state
        ply = state.ply
        self.clamps = list(clamps)
        cls = {"numba": NumbaBending, "ufl": UFLBending}[assembly]
        self.bend = cls(ply, [c.facets for c in self.clamps], moment_edges, alpha=alpha)
        self.alpha = float(alpha)
        self.f = self.bend.f_b.x.array
        self.f_clamp = None if self.bend.f_clamp is None else self.bend.f_clamp.x.array
        numba_bending = assembly == "numba"
        self.fused_cells = numba_bending and np.array_equal(self.bend.d2_owned, ply.d2NdX2)
        self.ghosts_forward = (self.bend.M_q,) if numba_bending else ()
        self.ghosts_reverse = ((self.bend.f_b,) + (() if self.bend.f_clamp is None
                                                   else (self.bend.f_clamp,))
                               if numba_bending else ())
        self.in_plane = None                 # the in-plane term fused into the facet loop
        self.reference_critical = np.inf

    @property
    def works(self) -> list:
        """(label, force) of the shares of the internal work the balance reports: the bending
        force, and within it the slope clamps' terms."""
        return [("bending", self.f)] + ([] if self.f_clamp is None
                                        else [("slope_clamps", self.f_clamp)])

    def set_time(self, t: float) -> None:
        """The clamps' prescribed normals n̂(t)."""
        for c, nh in zip(self.clamps, self.bend.n_hat):
            nh.value[:] = c.normal(t)

    def cell_pass(self) -> None:
        """M_ref of the owned cells into the facets' carrier (the numba variant's ghost cells
        follow by ``ghosts_forward``; the UFL one scatters its own)."""
        if isinstance(self.bend, NumbaBending):
            self.bend.store_moments(self.state.M)
        else:
            self.bend.set_moments(self.state.M)

    def facet_pass(self) -> None:
        """The facet terms (with the cell term when not fused; UFL: all, summed over
        processes)."""
        if not isinstance(self.bend, NumbaBending):
            self.bend.force()
        elif self.in_plane is not None:
            self.bend.add_forces(cells=False, in_plane=self.in_plane)
        else:
            self.bend.add_forces(cells=not self.fused_cells)

    def force(self) -> np.ndarray:
        return self.f

    def stable_time_step(self, comm, deformed: bool = False) -> tuple:
        ply = self.state.ply
        if not deformed:
            self.reference_critical = bending_stable_time_step(ply, comm, self.alpha)["critical"]
            return self.reference_critical, f"bending (ply '{ply.name}')"
        f, r, at = bending_step_factor(ply, comm)
        return (self.reference_critical * f,
                f"bending (ply '{ply.name}', cells thinned to h/h0 = {r:.3f} "
                f"near X = ({at[0]:.1f}, {at[1]:.1f}) mm)")
