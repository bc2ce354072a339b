r"""A ply as a discretised membrane shell: spaces, UFL virtual work, lumped mass, stable step.

Each ply is flat in its reference: a 2D mesh with coordinates X = (X1, X2) and a 3-component
position field x(X) in Lagrange degree 1 or 2 (DESIGN §2). The internal virtual work is the UFL
form

    δW_int = ∫_{A₀} S : sym(Fᵀ ∇δx) dA₀,   F = ∇x (3x2),

with the second Piola–Kirchhoff resultant S in a quadrature space filled by the material
kernel. The quadrature rule has the element's degree (P1: one point, P2: three points; FENICSX-
NOTES pitfall 3) and is the same rule used by the fast path of :mod:`fenicsx_drape.physics.kernels`.

Lumped mass (DESIGN §6): HRZ, i.e. per cell the diagonal of the consistent mass matrix scaled to
the cell's mass ρ_A A_e, which is the row sum for P1 and keeps every P2 node positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem

from fenicsx_drape import compat
from fenicsx_drape.physics.material import STATE_SIZE, FabricLaw, right_stretch_tensors


@dataclass
class PlyDiscretisation:
    """Everything a ply needs in the step loop, as flat arrays on this rank.

    Node-major position arrays have 3 entries per node of the position space (owned nodes
    first, then ghosts); only the first ``3 n_owned`` entries are advanced, ghosts are copied
    from their owners after each step.
    """

    name: str
    msh: object
    V: object                 # position space (Lagrange, 3 components)
    degree: int
    x_fn: object              # dolfinx Function holding the current positions
    f_fn: object              # dolfinx Function holding the internal force
    X: np.ndarray             # reference positions (3 n_nodes,), including the ply height z
    mass: np.ndarray          # lumped mass per entry (3 n_nodes,), after mass scaling
    n_owned: int              # owned nodes
    cell_dofs: np.ndarray     # (n_owned_cells, n_dofs) node indices
    dNdX: np.ndarray          # (n_owned_cells, n_q, n_dofs, 2)
    wdet: np.ndarray          # (n_owned_cells, n_q)
    quad_points: np.ndarray   # reference quadrature points (n_q, 2)
    a1: np.ndarray            # reference warp direction (2,)
    a2: np.ndarray            # reference weft direction (2,)
    law: FabricLaw
    areal_density: float
    mass_scaling: float = 1.0
    d2NdX2: np.ndarray | None = None   # (n_owned_cells, n_dofs, 3) φ,11 φ,22 φ,12 (bending plies)

    @property
    def has_bending(self) -> bool:
        """Out-of-plane bending stiffness (D11, D22, D12): the curvature work exists."""
        return self.law.has_bending

    @property
    def has_in_plane_bending(self) -> bool:
        """In-plane yarn bending (:mod:`fenicsx_drape.physics.inplane_bending`) exists."""
        return self.law.has_in_plane_bending

    @property
    def x(self) -> np.ndarray:
        """The positions (3 n_nodes,): ``x_fn``'s array, its view made once (dolfinx makes a
        new one at each ``x_fn.x.array``: 3 µs, and the step reads x ≈ 40 times)."""
        view = self.__dict__.get("_x_view")
        if view is None or self.__dict__.get("_x_of") is not self.x_fn:
            view = self.x_fn.x.array
            self.__dict__["_x_view"], self.__dict__["_x_of"] = view, self.x_fn
        return view

    @property
    def n_points(self) -> int:
        return self.wdet.size


def fibre_axes(warp_angle_deg: float):
    """Reference warp a1⁰ = (cos θ, sin θ) and weft a2⁰ = (−sin θ, cos θ)."""
    t = np.deg2rad(warp_angle_deg)
    return np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])


def reference_cell_geometry(msh, degree: int, n_cells: int):
    """Basis gradients dφ_i/dX at the quadrature points and weights w_q |det J| per cell.

    Cells are straight triangles (P1 geometry): J = [x₁ − x₀, x₂ − x₀] and
    ∇_X φ_i = J⁻ᵀ ∇_ξ φ_i. Returns (dNdX (n_cells, n_q, n_dofs, 2), wdet (n_cells, n_q), points).
    """
    pts, wts = compat.quadrature_rule(degree)
    tab = compat.lagrange_tabulate(degree, pts, 1)       # (3, n_q, n_dofs)
    dxi = np.stack([tab[1], tab[2]], axis=-1)            # (n_q, n_dofs, 2)
    nodes = compat.geometry_cell_nodes(msh)[:n_cells]
    xy = msh.geometry.x[:, :2][nodes]                    # (n_cells, 3, 2)
    J = np.stack([xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]], axis=-1)   # J[c, i, a] = ∂X_i/∂ξ_a
    det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    if n_cells and np.min(det) <= 0.0:
        raise ValueError("mesh has an inverted or degenerate triangle (det J <= 0)")
    Jinv = np.linalg.inv(J)                              # Jinv[c, a, i] = ∂ξ_a/∂X_i
    dNdX = np.einsum("qna,cai->cqni", dxi, Jinv)
    wdet = wts[None, :] * det[:, None]
    return np.ascontiguousarray(dNdX), np.ascontiguousarray(wdet), pts


def reference_second_derivatives(msh, degree: int, n_cells: int) -> np.ndarray:
    """Second derivatives (φ,11, φ,22, φ,12) of the basis per straight cell (n_cells, n_dofs, 3).

    On a straight triangle X(ξ) is affine, so ∂²φ/∂X_i∂X_j = Σ_ab (J⁻¹)_ai (J⁻¹)_bj ∂²φ/∂ξ_a∂ξ_b,
    constant over the cell for P2 (zero for P1).
    """
    tab = compat.lagrange_tabulate(degree, np.array([[1.0 / 3.0, 1.0 / 3.0]]), 2)[:, 0, :]
    # basix derivative order: 0, d/dξ0, d/dξ1, d²/dξ0², d²/dξ0dξ1, d²/dξ1²
    Hxi = np.empty((tab.shape[1], 2, 2))
    Hxi[:, 0, 0], Hxi[:, 0, 1], Hxi[:, 1, 0], Hxi[:, 1, 1] = tab[3], tab[4], tab[4], tab[5]
    nodes = compat.geometry_cell_nodes(msh)[:n_cells]
    xy = msh.geometry.x[:, :2][nodes]
    J = np.stack([xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]], axis=-1)
    Jinv = np.linalg.inv(J) if n_cells else np.zeros((0, 2, 2))
    H = np.einsum("cai,cbj,nab->cnij", Jinv, Jinv, Hxi)
    return np.ascontiguousarray(np.stack([H[..., 0, 0], H[..., 1, 1], H[..., 0, 1]], axis=-1))


def hrz_shares(degree: int) -> np.ndarray:
    """M^e_ii / Σ_j M^e_jj (n_dofs,): each node's share of a straight cell's mass under HRZ
    lumping, M^e_ij = ∫_e φ_i φ_j dA (the same fractions on every straight cell)."""
    pts, wts = compat.quadrature_rule(2 * degree)
    phi = compat.lagrange_tabulate(degree, pts, 0)[0]     # (n_q, n_dofs)
    diag_ref = np.einsum("q,qn->n", wts, phi ** 2)        # ∫ φ_i² on the reference cell
    return diag_ref / diag_ref.sum()


def hrz_lumped_mass(msh, V, degree: int, areal_density: float, n_cells: int, cell_dofs):
    """HRZ lumped nodal mass (n_nodes,) on this rank, summed over processes.

    m_i = Σ_e ρ_A A_e M^e_ii / Σ_j M^e_jj with M^e_ij = ∫_e φ_i φ_j dA (consistent mass).
    """
    share = hrz_shares(degree)
    nodes = compat.geometry_cell_nodes(msh)[:n_cells]
    xy = msh.geometry.x[:, :2][nodes]
    area = 0.5 * np.abs((xy[:, 1, 0] - xy[:, 0, 0]) * (xy[:, 2, 1] - xy[:, 0, 1])
                        - (xy[:, 2, 0] - xy[:, 0, 0]) * (xy[:, 1, 1] - xy[:, 0, 1]))
    m_fn = fem.Function(V)
    m = m_fn.x.array.reshape(-1, 3)
    m[:] = 0.0
    np.add.at(m[:, 0], cell_dofs.ravel(), (areal_density * area[:, None] * share[None, :]).ravel())
    m[:, 1] = m[:, 0]
    m[:, 2] = m[:, 0]
    compat.scatter_reverse_add(m_fn)
    compat.scatter_forward(m_fn)
    return m_fn.x.array.copy()


def build_ply(name, comm, points, cells, degree, law: FabricLaw, areal_density, warp_angle,
              z=0.0, mass_scaling=1.0) -> PlyDiscretisation:
    """Distribute the reference mesh, build the position space and the fast-path cell data."""
    if degree not in (1, 2):
        raise ValueError(f"ply '{name}': element degree must be 1 or 2, got {degree}")
    msh = compat.create_ply_mesh(comm, points, cells)
    V = compat.position_space(msh, degree)
    n_cells = compat.num_owned_cells(msh)
    cdofs = np.ascontiguousarray(compat.cell_dofs(V)[:n_cells], dtype=np.int64)
    dNdX, wdet, qpts = reference_cell_geometry(msh, degree, n_cells)
    X = V.tabulate_dof_coordinates()[:, :3].copy()
    X[:, 2] = z
    x_fn = fem.Function(V, name="position")
    x_fn.x.array[:] = X.ravel()
    f_fn = fem.Function(V, name="internal_force")
    mass = hrz_lumped_mass(msh, V, degree, areal_density, n_cells, cdofs) * mass_scaling
    a1, a2 = fibre_axes(warp_angle)
    d2 = None
    if law.has_bending or law.has_in_plane_bending:
        if degree != 2:
            raise ValueError(f"ply '{name}': bending (D11, D22, D12 > 0 or in-plane yarn "
                             f"bending) needs element degree 2 (P2 C0 interior penalty, "
                             f"DESIGN §4), got degree {degree}")
        d2 = reference_second_derivatives(msh, degree, n_cells)
    return PlyDiscretisation(name=name, msh=msh, V=V, degree=degree, x_fn=x_fn, f_fn=f_fn,
                             X=X.ravel().copy(), mass=mass, n_owned=compat.num_owned_dofs(V),
                             cell_dofs=cdofs, dNdX=dNdX, wdet=wdet, quad_points=qpts, a1=a1, a2=a2,
                             law=law, areal_density=areal_density, mass_scaling=mass_scaling,
                             d2NdX2=d2)


# --- the UFL definition of the membrane virtual work ------------------------------------------

def membrane_virtual_work(x, S_q, v, degree: int):
    """δW_int = ∫ (F S) : ∇δx dA₀ with S = [[S11, S12], [S12, S22]] from the quadrature
    coefficient ``S_q`` = (S11, S22, S12)."""
    F = ufl.grad(x)
    S = ufl.as_matrix([[S_q[0], S_q[2]], [S_q[2], S_q[1]]])
    dx = ufl.dx(metadata={"quadrature_degree": degree, "quadrature_rule": "default"})
    return ufl.inner(ufl.dot(F, S), ufl.grad(v)) * dx


def _assemble_into(fn, form) -> np.ndarray:
    """fn ← assembled vector of ``form`` (owned entries summed over processes); its array."""
    f = fn.x.array
    f[:] = 0.0
    fem.assemble_vector(f, form)
    compat.scatter_reverse_add(fn)
    return f


class UFLMembrane:
    """The membrane internal force assembled by dolfinx from the UFL form (the definition).

    Used by the tests to check the fast path, and available as ``solver.assembly = "ufl"``.
    """

    def __init__(self, ply: PlyDiscretisation):
        self.ply = ply
        self.Q = compat.quadrature_space(ply.msh, ply.degree, 3)
        self.S_q = fem.Function(self.Q)
        v = ufl.TestFunction(ply.V)
        self.form = fem.form(membrane_virtual_work(ply.x_fn, self.S_q, v, ply.degree))
        n_cells = ply.cell_dofs.shape[0]
        self.qdofs = compat.cell_dofs(self.Q)[:n_cells]

    def set_stress(self, S: np.ndarray) -> None:
        """Write per-point S (n_cells n_q, 3), cell → point order, into the quadrature space."""
        n_q = self.ply.quad_points.shape[0]
        arr = self.S_q.x.array.reshape(-1, 3)
        arr[self.qdofs.reshape(-1)] = S.reshape(-1, n_q, 3).reshape(-1, 3)
        compat.scatter_forward(self.S_q)

    def force(self, out: np.ndarray) -> None:
        """Assemble f_int (local, owned entries summed over processes) into ``out``."""
        out[:] = _assemble_into(self.ply.f_fn, self.form)


# --- bending: the UFL cell + facet forms (DESIGN §4b) -------------------------------------------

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
    objective (δκ and θ are) and costs one more facet integrand; DESIGN §4a measured the
    symmetric form converging at O(h²) as well.

    ``clamp_edges``: list of facet index arrays (local, boundary facets whose nodes are all in
    the clamp), one per clamp; ``moment_edges``: list of facet arrays of edge-moment loads, whose
    external virtual work is δW_m = m ∫ δφ ds₀ (see :func:`edge_rotation_variation`; the value
    of m is a Constant per load in ``self.moment``, set by the solver). ``f_clamp`` (None
    without clamped edges): the clamped-edge terms alone, also contained in ``f_b``, the force
    through which the slope clamps act (the solver counts its work as the clamps').

    Cost: a dolfinx assembly of the cell, dS and ds forms per step, ≈ 2–4 µs per cell
    (benchmarks/bending_cost.py). The solver's default is the same force from the numba loops of
    :class:`fenicsx_drape.physics.bending_kernel.NumbaBending` (equal to ≤ 1e-11 relative,
    tests/test_bending_numba.py, ≈ 4–7× faster); this class stays the definition, selected by
    ``solver.bending_assembly = "ufl"``.
    """

    def __init__(self, ply: PlyDiscretisation, clamp_edges=(), moment_edges=(), alpha=8.0,
                 facet_degree=2, symmetric=True):
        from . import bending as B
        self.ply = ply
        msh = ply.msh
        law = ply.law
        self.alpha = float(alpha)
        self.D_bar = max(B.edge_bending_stiffness(law.D11, law.D22), 2.0 * law.D12)
        self.Q = compat.quadrature_space(msh, 2, 3)
        self.M_q = fem.Function(self.Q, name="M_ref")
        self.facet_moment = B.FacetMoment(msh, degree=1, qdegree=2)
        n_cells = ply.cell_dofs.shape[0]
        self.qdofs = compat.cell_dofs(self.Q)[:n_cells]
        x = ply.x_fn
        v = ufl.TestFunction(ply.V)
        form = B.bending_virtual_work(x, v, self.M_q, self.facet_moment.fn, self.D_bar,
                                      alpha=self.alpha, facet_degree=facet_degree)
        # symmetrising term (see the class docstring): −∫ {ν·D⁰[δκ]·ν} θ on every penalised edge
        self.symmetric = bool(symmetric)
        dkappa = ufl.derivative(B.curvature(x), x, v)
        nu = ufl.FacetNormal(msh)
        if self.symmetric:
            mdS = {"quadrature_degree": facet_degree}
            dS = ufl.dS(domain=msh, metadata=mdS)
            th = B.kink_angle(x)
            Ml_p = B._nn(reference_moment(dkappa("+"), law, ply.a1, ply.a2), nu("+"))
            Ml_m = B._nn(reference_moment(dkappa("-"), law, ply.a1, ply.a2), nu("+"))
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
                th = B.clamp_kink_angle(x, nh)
                dth = ufl.derivative(th, x, v)
                Mnn = B._nn(self.facet_moment.fn, nu)
                term = (-Mnn + self.alpha * self.D_bar / h * th) * dth * ds
                if self.symmetric:
                    term += -B._nn(reference_moment(dkappa, law, ply.a1, ply.a2), nu) * th * ds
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
        f = _assemble_into(self.f_b, self.form)
        if self.f_clamp is not None:
            f += _assemble_into(self.f_clamp, self.clamp_form)
        return f

    def moment_force(self) -> np.ndarray:
        """External force of the edge moments at their current values (zeros if none)."""
        return _assemble_into(self.f_moment, self.moment_form)


def bending_facet_tags(msh, clamp_edges=(), moment_edges=()):
    """MeshTags of the bending boundary facets: clamp k → k + 1, edge moment j → 1000 + j; a
    facet listed twice keeps its first tag (clamps before moments). None if there are none.
    Shared by :class:`UFLBending` and :class:`bending_kernel.NumbaBending` (same facet sets)."""
    from dolfinx import mesh as dmesh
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
    χ_αβ = a_α·κ·a_β (the law of DESIGN §3 at γ = 0)."""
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
    from fenicsx_drape.physics.bending import cell_normal
    msh = x.function_space.mesh
    nu = ufl.FacetNormal(msh)
    tau = ufl.as_vector([-nu[1], nu[0]])
    t = ufl.dot(ufl.grad(x), tau)
    t = t / ufl.sqrt(ufl.dot(t, t))
    n = cell_normal(x)
    dn = ufl.derivative(n, x, v)
    return -ufl.dot(ufl.cross(n, dn), t)


def shortest_edge(ply: PlyDiscretisation, comm) -> float:
    """ℓ_min: the shortest reference cell edge of the ply over all ranks."""
    nc = ply.cell_dofs.shape[0]
    l_min = np.inf
    if nc:
        nodes = compat.geometry_cell_nodes(ply.msh)[:nc]
        l_min = float(triangle_shape(ply.msh.geometry.x[nodes])[1].min())
    return comm.allreduce(l_min, op=_min_op())


def bending_stable_time_step(ply: PlyDiscretisation, comm, alpha=8.0) -> dict:
    """Critical step of the bending operator (DESIGN §4a): Δt_b = 2/√λ_max with
    λ_max = LAMBDA_MAX_H4 (α/8) D̄ / (ρ_A ℓ_min⁴), ℓ_min the shortest cell edge of the ply,
    ρ_A after mass scaling (bending.bending_time_step, measured constant 4.6e3: the largest
    over the mesh kinds measured there)."""
    from . import bending as B
    law = ply.law
    D_bar = max(B.edge_bending_stiffness(law.D11, law.D22), 2.0 * law.D12)
    l_min = shortest_edge(ply, comm)
    crit = B.bending_time_step(D_bar, ply.areal_density * ply.mass_scaling, l_min, alpha,
                               safety=1.0)
    return {"critical": float(crit), "min_edge": l_min, "D_bar": D_bar}


# --- stable time step ------------------------------------------------------------------------

def membrane_stiffness_voigt(law: FabricLaw, a1, a2) -> np.ndarray:
    """In-plane tangent at the reference, Voigt (11, 22, 2·12) in X axes.

    In the fibre basis (γ = 0) N11 = C11 ε11, N22 = C22 ε22, N12 = C12 γ12, so
    D_f = diag(C11, C22, max C12 over 0..60°); rotated to X axes by the fibre angle.
    """
    c12_max = float(np.max(law.c12(np.linspace(0.0, np.pi / 3, 61))))
    Df = np.diag([law.C11, law.C22, max(c12_max, 0.0)])
    c, s = a1[0], a1[1]
    # strain transformation ε_f = T ε_X (engineering shear)
    T = np.array([[c * c, s * s, c * s],
                  [s * s, c * c, -c * s],
                  [-2 * c * s, 2 * c * s, c * c - s * s]])
    return T.T @ Df @ T


def membrane_element_stiffness(ply: PlyDiscretisation, F=None) -> np.ndarray:
    """In-plane stiffness of every owned cell, K_e = Σ_q w_q|J| Bᵀ D B with B the
    strain–displacement matrix (ε11, ε22, 2ε12) of the in-plane dofs, ordered (u_x, u_y) per
    node: (n_cells, 2 n_dofs, 2 n_dofs); K_e = G_eᵀ G_e with G_e of
    :func:`membrane_element_factor`."""
    G = membrane_element_factor(ply, F)
    return np.matmul(G.transpose(0, 2, 1), G)


def membrane_element_factor(ply: PlyDiscretisation, F=None) -> np.ndarray:
    """G_e (n_cells, 3 n_q, 2 n_dofs) with K_e = G_eᵀ G_e (:func:`membrane_element_stiffness`):
    the rows √(w_q|J|) L_qᵀ B_q of every point, D_q = L_q L_qᵀ. Its n_q·3 rows are fewer than
    the 2 n_dofs columns (9 against 12 for P2), and the nonzero eigenvalues of GᵀG and G Gᵀ
    are the same, so the stable step takes the smaller matrix (:func:`stable_time_step`).

    At the reference (``F`` None) D is :func:`membrane_stiffness_voigt`. With the deformation
    gradient ``F`` (n_points, 3, 2) of a deformed ply, the stiffness of the current
    configuration in the tangent frame R of the polar decomposition F = R U: gradients
    ∇ₓφ = U⁻¹∇_Xφ, areas J dA₀ (J = det U), and the yarns along their current directions
    ã = U a⁰/|U a⁰|, so that

        D = C11 t₁t₁ᵀ + C22 t₂t₂ᵀ + C12 s sᵀ,   t = (ã_x², ã_y², ã_x ã_y),
        s = (2ã₁ₓã₂ₓ, 2ã₁ᵧã₂ᵧ, ã₁ₓã₂ᵧ + ã₁ᵧã₂ₓ)

    (C12 the largest over 0..60°), which at F = I is the same D. A sheared cell is thinner
    across the yarns, and this is what the step has to follow (:func:`stable_time_step`).
    """
    g = ply.dNdX                                       # (nc, nq, nd, 2)
    nc, nq, nd, _ = g.shape
    law = ply.law
    w = ply.wdet
    if F is None:
        lam, Q = np.linalg.eigh(membrane_stiffness_voigt(law, ply.a1, ply.a2))
        Lt = np.broadcast_to((Q * np.sqrt(np.maximum(lam, 0.0))).T, (nc, nq, 3, 3))
    else:
        F = np.asarray(F).reshape(nc, nq, 3, 2)
        # U = √(FᵀF) in closed form, U⁻¹, det U
        U, U_inv, det_u = right_stretch_tensors(np.matmul(F.transpose(0, 1, 3, 2), F),
                                                floor=1e-300)
        g = np.matmul(g, U_inv)
        w = w * det_u
        t1 = np.matmul(U, ply.a1)
        t2 = np.matmul(U, ply.a2)
        t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
        t2 /= np.linalg.norm(t2, axis=-1, keepdims=True)
        c12_max = max(float(np.max(law.c12(np.linspace(0.0, np.pi / 3, 61)))), 0.0)

        def voigt(a):
            return np.stack([a[..., 0] ** 2, a[..., 1] ** 2, a[..., 0] * a[..., 1]], axis=-1)

        sh = np.stack([2 * t1[..., 0] * t2[..., 0], 2 * t1[..., 1] * t2[..., 1],
                       t1[..., 0] * t2[..., 1] + t1[..., 1] * t2[..., 0]], axis=-1)
        # D = L Lᵀ with the columns of L = √C11 t₁, √C22 t₂, √C12 s (Voigt vectors)
        Lt = np.stack([math.sqrt(law.C11) * voigt(t1), math.sqrt(law.C22) * voigt(t2),
                       math.sqrt(c12_max) * sh], axis=-2)
    B = np.zeros((nc, nq, 3, 2 * nd))
    B[:, :, 0, 0::2] = g[..., 0]
    B[:, :, 1, 1::2] = g[..., 1]
    B[:, :, 2, 0::2] = g[..., 1]
    B[:, :, 2, 1::2] = g[..., 0]
    G = np.matmul(Lt, B) * np.sqrt(w)[:, :, None, None]
    return G.reshape(nc, nq * 3, 2 * nd)


def stable_time_step(ply: PlyDiscretisation, comm, F=None) -> dict:
    """Critical central-difference step of the membrane from element eigenvalues.

    Each cell's in-plane stiffness K_e = Σ_q w_q|J| Bᵀ D B and lumped mass M_e bound the global
    highest frequency: ω_max² ≤ max_e λ_max(M_e^{-½} K_e M_e^{-½}), so Δt_crit = 2/ω_max is safe
    (the out-of-plane direction of a flat, unstressed membrane has no stiffness). With ``F``
    (the current deformation gradient at the points) the same bound for the current
    configuration (:func:`membrane_element_stiffness`; the masses do not change). Also returns
    the wave-speed estimate min ℓ_e / c, c = √(max(C11, C22)/ρ_A) of DESIGN §6, for the log.
    """
    nc = ply.dNdX.shape[0]
    lam_max = 0.0
    min_alt = np.inf
    if nc:
        G = membrane_element_factor(ply, F)
        # each cell's own HRZ masses (its share of the assembled nodal masses)
        share = hrz_shares(ply.degree)
        area = ply.wdet.sum(axis=1)
        me = ply.mass_scaling * ply.areal_density * area[:, None] * share[None, :]
        minv = 1.0 / np.sqrt(np.repeat(me, 2, axis=1))
        # λ_max(M⁻½ GᵀG M⁻½) = λ_max(H Hᵀ), H = G M⁻½: 9x9 for P2 instead of 12x12
        H = G * minv[:, None, :]
        lam_max = float(np.max(np.linalg.eigvalsh(np.matmul(H, H.transpose(0, 2, 1)))[:, -1]))
        nodes = compat.geometry_cell_nodes(ply.msh)[:nc]
        min_alt = float(triangle_shape(ply.msh.geometry.x[nodes])[0].min())
    lam_max = comm.allreduce(lam_max, op=_max_op())
    min_alt = comm.allreduce(min_alt, op=_min_op())
    c = np.sqrt(max(ply.law.C11, ply.law.C22) / (ply.areal_density * ply.mass_scaling))
    return {"critical": 2.0 / np.sqrt(lam_max) if lam_max > 0 else np.inf,
            "wave_speed_estimate": min_alt / c, "min_altitude": min_alt, "wave_speed": c}


def triangle_shape(P: np.ndarray) -> tuple:
    """(shortest altitude, shortest edge) of each triangle with vertices P (n, 3, 3):
    h = 2A / (longest edge), 2A = |(P₁ − P₀) × (P₂ − P₁)|."""
    e = [P[:, (i + 1) % 3] - P[:, i] for i in range(3)]
    two_area = np.linalg.norm(np.cross(e[0], e[1]), axis=1)
    lengths = np.stack([np.linalg.norm(v, axis=1) for v in e])
    return two_area / lengths.max(axis=0), lengths.min(axis=0)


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
    l_min = comm.allreduce(float(l_c.min()) if nc else np.inf, op=_min_op())
    f = (l_c / l_min) ** 2 * ratio
    k = int(np.argmin(f)) if nc else -1
    mine = ((float(f[k]), float(ratio[k]), *X0[k, :, :2].mean(axis=0).tolist()) if nc
            else (np.inf, 1.0, 0.0, 0.0))
    best = comm.allreduce(mine, op=_min_op())
    return best[0], best[1], (best[2], best[3])


def _max_op():
    from mpi4py import MPI
    return MPI.MAX


def _min_op():
    from mpi4py import MPI
    return MPI.MIN
