r"""Independent bending of a ply: P2 C0 interior-penalty Kirchhoff–Love forms (DESIGN §4b).

Kinematics (DESIGN §2), on the flat 2D reference mesh (straight triangles) with the P2 position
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

Moments: M_ref (per reference area, work conjugate of κ, DESIGN §3 step 5) lives in a degree-2
quadrature space with 3 components (M11, M22, M12), exactly like S in shell.py. Quadrature
functions cannot be used in dS integrals, so {M_νν} is taken from a *facet moment* field: a
3-component DG0 or DG1 field (M11, M22, M12) per cell, restricted to both sides in the form (a
single scalar per facet cannot serve: ν differs per facet of a cell; a Crouzeix–Raviart
field is linear and discontinuous along the edge, not one value per facet). `FacetMoment`
fills it from the quadrature values (DG0: cell mean; DG1: the linear field through the three
quadrature points, which reproduces M_ref exactly where it is known). For the linearised plate
and other checks, UFL expressions of x may be passed in place of both fields.

Quadrature: the cell integral uses the degree of the quadrature space (2), the facet integrals
a fixed degree (default 2: exact for the linearised P2 terms); both are always set explicitly
(FENICSX-NOTES pitfall 3; the estimated degree of the nonlinear θ would be huge).

Strain inconsistency (documented, accepted for nearly inextensible fabrics): the facet terms use
reference lengths and the reference co-normal, the exact work of a kink uses current ones; they
differ by the membrane strain (≤ 1e-3 for G1151).
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh

from fenicsx_drape import compat
__all__ = ["cell_normal", "curvature", "moment_tensor", "kink_angle", "clamp_kink_angle",
           "bending_virtual_work", "facet_moment_space", "FacetMoment", "facet_tags",
           "edge_bending_stiffness", "linear_bending_stiffness", "plate_deflection",
           "bending_eigenvalue_max", "bending_time_step",
           "LAMBDA_MAX_H4"]

#: Measured λ_max ℓ⁴ ρ_A / D̄ of the linearised bending operator (K w = λ M w, HRZ-lumped P2
#: mass) at α = 8, h_F = edge length, ℓ = the mesh's shortest edge; λ_max ∝ α for α ≥ 4.
#: 0° aligned lattice 4.46e3 / 4.56e3 / 4.59e3 (h = 1/8, 1/16, 1/32, = leg); unstructured gmsh
#: 2.6e3–2.9e3; 45° diamond lattice 2.9e3; 30° cut lattice 1.7e3. (DESIGN §4a's "2.5e4 with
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
    a DG0 field, averaged in dS); alpha: penalty factor (DESIGN: 8); h_F: facet size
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


# --- linear verification helpers (static plate, eigenvalues) -----------------------------------

def _linear_moment(kappa, D, nu_p):
    """M = D[(1−ν)κ + ν tr κ I] as (M11, M22, M12)."""
    tr = kappa[0, 0] + kappa[1, 1]
    return ufl.as_vector([D * ((1 - nu_p) * kappa[0, 0] + nu_p * tr),
                          D * ((1 - nu_p) * kappa[1, 1] + nu_p * tr),
                          D * (1 - nu_p) * kappa[0, 1]])


def linear_bending_stiffness(x_fn, D=1.0, nu_p=0.0, alpha=8.0, clamped=None, h_F=None):
    """Tangent stiffness of the bending forms at the current x (isotropic M = D[(1−ν)κ + ν trκ I]
    in both the cell and the facet terms), by ufl.derivative; scipy CSR on local dofs (serial).
    """
    import scipy.sparse as sp
    import dolfinx.fem.petsc  # noqa: F401  (registers fem.petsc)
    V = x_fn.function_space
    v = ufl.TestFunction(V)
    du = ufl.TrialFunction(V)
    m = _linear_moment(curvature(x_fn), D, nu_p)
    R = bending_virtual_work(x_fn, v, m, m, D, alpha=alpha, h_F=h_F, clamped=clamped)
    K = ufl.derivative(R, x_fn, du)
    A = fem.petsc.assemble_matrix(fem.form(K))
    A.assemble()
    ai, aj, av = A.getValuesCSR()
    n = A.getSize()[0]
    K_csr = sp.csr_matrix((av, aj, ai), shape=(n, n))
    A.destroy()
    return K_csr


def _build_flat_ply(points, cells, comm=None):
    from mpi4py import MPI
    from fenicsx_drape.physics.material import FabricLaw
    from fenicsx_drape.physics.shell import build_ply
    comm = MPI.COMM_SELF if comm is None else comm
    return build_ply("bending", comm, points, cells, 2, FabricLaw(C11=1.0, C22=1.0), 1.0, 0.0)


def _point_value(V, u_arr, comp, point):
    """Value of component ``comp`` of the P2 field at a reference point (serial, numpy)."""
    msh = V.mesh
    nodes = compat.geometry_cell_nodes(msh)
    xy = msh.geometry.x[:, :2][nodes]
    p = np.asarray(point, dtype=float)
    J = np.stack([xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]], axis=-1)
    xi = np.linalg.solve(J, (p - xy[:, 0])[..., None])[..., 0]
    lam = np.stack([1 - xi[:, 0] - xi[:, 1], xi[:, 0], xi[:, 1]], axis=1)
    c = int(np.argmax(lam.min(axis=1)))
    phi = compat.lagrange_tabulate(2, xi[c][None, :], 0)[0][0]
    dofs = compat.cell_dofs(V)[c]
    return float(phi @ u_arr.reshape(-1, 3)[dofs, comp])


def plate_deflection(points, cells, D=1.0, f=1.0, nu_p=0.0, alpha=8.0, h_F=None,
                     centre=(0.5, 0.5)):
    """Static clamped plate, linearised about the flat ply: w = 0 on the boundary (strong),
    zero slope by the clamped-edge terms (n̂ = e_z), in-plane dofs fixed; uniform load f.
    Returns (w at ``centre``, info dict). Serial. For D = f = 1 on the unit square w(centre)
    is the coefficient 0.00126532 (tests/references.py).

    ν-independence: ½∫M:κ = ½D∫(Δw)² − D(1−ν)∫det∇²w and det∇²w = (w,1 w,22),1 − (w,1 w,12),2
    is a divergence whose boundary integral vanishes when ∇w = 0 on ∂Ω (w ∈ H²₀, by density),
    so the clamped plate does not depend on ν (discretely only to O(h²): measured 3e-5 / 4e-4
    relative between ν = 0 and 0.5 at h = 1/16, lattice / gmsh). For the fibre-frame law at γ = 0
    (M12 = 2 D12 χ12) the energy is ½(D11κ11² + D22κ22² + 4D12κ12²); it matches the isotropic
    clamped plate modulo the null Lagrangian iff D11 = D22 = D and D12 = D/2 (not D12 = D).
    """
    import scipy.sparse.linalg as spla
    ply = _build_flat_ply(points, cells)
    V = ply.V
    msh = ply.msh
    tags = facet_tags(msh, compat.exterior_facets(msh))
    K = linear_bending_stiffness(ply.x_fn, D, nu_p, alpha, clamped=(tags, 1), h_F=h_F)
    v = ufl.TestFunction(V)
    b = fem.Function(V)
    dxq = ufl.dx(metadata={"quadrature_degree": 2})
    fem.assemble_vector(b.x.array, fem.form(f * v[2] * dxq))
    nn = ply.X.size // 3
    bnd = np.zeros(nn, bool)
    bnd[compat.boundary_nodes(V)] = True
    free = 3 * np.flatnonzero(~bnd) + 2
    Kff = K[free][:, free].tocsc()
    w = np.zeros(3 * nn)
    w[free] = spla.spsolve(Kff, b.x.array[free])
    asym = spla.norm(Kff - Kff.T) / spla.norm(Kff)
    return _point_value(V, w, 2, centre), {"n_cells": len(cells), "n_free": free.size,
                                            "asymmetry": asym, "ply": ply, "K": K, "w": w}


def bending_eigenvalue_max(points, cells, D=1.0, rho_A=1.0, alpha=8.0, clamped=True, h_F=None):
    """Highest eigenvalue λ of K w = λ M w with the HRZ-lumped P2 mass (out-of-plane dofs).

    Returns (λ_max of the full non-symmetric K via eigs, λ_max of its symmetric part via eigsh,
    largest |Im λ| / Re λ among the top eigenvalues found).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    ply = _build_flat_ply(points, cells)
    msh, V = ply.msh, ply.V
    tags = facet_tags(msh, compat.exterior_facets(msh)) if clamped else None
    K = linear_bending_stiffness(ply.x_fn, D, 0.0, alpha, clamped=(tags, 1) if clamped else None,
                                 h_F=h_F)
    nn = ply.X.size // 3
    mass = ply.mass.reshape(-1, 3)[:, 2] * rho_A
    z = 3 * np.arange(nn) + 2
    if clamped:
        bnd = np.zeros(nn, bool)
        bnd[compat.boundary_nodes(V)] = True
        z = 3 * np.flatnonzero(~bnd) + 2
        mass = mass[~bnd]
    s = sp.diags(1.0 / np.sqrt(mass))
    A = (s @ K[z][:, z] @ s).tocsr()
    lam_s = spla.eigsh(0.5 * (A + A.T), k=1, which="LA", return_eigenvectors=False)[0]
    vals = spla.eigs(A, k=6, which="LR", return_eigenvectors=False)
    ratio = float(np.max(np.abs(vals.imag) / np.abs(vals.real)))
    return float(np.max(vals.real)), float(lam_s), ratio


def bending_time_step(D_bar, rho_A, l_min, alpha=8.0, safety=0.9, constant=LAMBDA_MAX_H4):
    """Δt_b = safety · 2/√λ_max, λ_max = constant · (α/8) · D̄ / (ρ_A ℓ_min⁴), ℓ_min the
    shortest edge of the ply mesh (an estimate from the measurements above: check it against
    `bending_eigenvalue_max` or a power iteration on a new kind of mesh)."""
    lam = constant * (alpha / 8.0) * D_bar / (rho_A * l_min ** 4)
    return safety * 2.0 / np.sqrt(lam)
