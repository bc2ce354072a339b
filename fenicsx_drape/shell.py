r"""A ply as a discretised membrane shell: spaces, UFL virtual work, lumped mass, stable step.

Each ply is flat in its reference: a 2D mesh with coordinates X = (X1, X2) and a 3-component
position field x(X) in Lagrange degree 1 or 2 (DESIGN §2). The internal virtual work is the UFL
form

    δW_int = ∫_{A₀} S : sym(Fᵀ ∇δx) dA₀,   F = ∇x (3x2),

with the second Piola–Kirchhoff resultant S in a quadrature space filled by the material
kernel. The quadrature rule has the element's degree (P1: one point, P2: three points; FENICSX-
NOTES pitfall 3) and is the same rule used by the fast path of :mod:`fenicsx_drape.kernels`.

Lumped mass (DESIGN §6): HRZ, i.e. per cell the diagonal of the consistent mass matrix scaled to
the cell's mass ρ_A A_e, which is the row sum for P1 and keeps every P2 node positive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem

from . import compat
from .material import STATE_SIZE, FabricLaw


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

    @property
    def x(self) -> np.ndarray:
        return self.x_fn.x.array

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


def hrz_lumped_mass(msh, V, degree: int, areal_density: float, n_cells: int, cell_dofs):
    """HRZ lumped nodal mass (n_nodes,) on this rank, summed over processes.

    m_i = Σ_e ρ_A A_e M^e_ii / Σ_j M^e_jj with M^e_ij = ∫_e φ_i φ_j dA (consistent mass).
    """
    pts, wts = compat.quadrature_rule(2 * degree)
    phi = compat.lagrange_tabulate(degree, pts, 0)[0]     # (n_q, n_dofs)
    diag_ref = np.einsum("q,qn->n", wts, phi ** 2)        # ∫ φ_i² on the reference cell
    share = diag_ref / diag_ref.sum()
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
    return PlyDiscretisation(name=name, msh=msh, V=V, degree=degree, x_fn=x_fn, f_fn=f_fn,
                             X=X.ravel().copy(), mass=mass, n_owned=compat.num_owned_dofs(V),
                             cell_dofs=cdofs, dNdX=dNdX, wdet=wdet, quad_points=qpts, a1=a1, a2=a2,
                             law=law, areal_density=areal_density, mass_scaling=mass_scaling)


# --- the UFL definition of the membrane virtual work ------------------------------------------

def membrane_virtual_work(x, S_q, v, degree: int):
    """δW_int = ∫ (F S) : ∇δx dA₀ with S = [[S11, S12], [S12, S22]] from the quadrature
    coefficient ``S_q`` = (S11, S22, S12)."""
    F = ufl.grad(x)
    S = ufl.as_matrix([[S_q[0], S_q[2]], [S_q[2], S_q[1]]])
    dx = ufl.dx(metadata={"quadrature_degree": degree, "quadrature_rule": "default"})
    return ufl.inner(ufl.dot(F, S), ufl.grad(v)) * dx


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
        f = self.ply.f_fn
        f.x.array[:] = 0.0
        fem.assemble_vector(f.x.array, self.form)
        compat.scatter_reverse_add(f)
        out[:] = f.x.array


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


def stable_time_step(ply: PlyDiscretisation, comm) -> dict:
    """Critical central-difference step of the membrane from element eigenvalues.

    Each cell's in-plane stiffness K_e = Σ_q w_q|J| Bᵀ D B and lumped mass M_e bound the global
    highest frequency: ω_max² ≤ max_e λ_max(M_e^{-½} K_e M_e^{-½}), so Δt_crit = 2/ω_max is safe
    (the out-of-plane direction of a flat, unstressed membrane has no stiffness). Also returns
    the wave-speed estimate min ℓ_e / c, c = √(max(C11, C22)/ρ_A) of DESIGN §6, for the log.
    """
    D = membrane_stiffness_voigt(ply.law, ply.a1, ply.a2)
    nc, nq, nd, _ = ply.dNdX.shape
    lam_max = 0.0
    min_alt = np.inf
    if nc:
        g = ply.dNdX
        B = np.zeros((nc, nq, 3, 2 * nd))
        B[:, :, 0, 0::2] = g[..., 0]
        B[:, :, 1, 1::2] = g[..., 1]
        B[:, :, 2, 0::2] = g[..., 1]
        B[:, :, 2, 1::2] = g[..., 0]
        K = np.einsum("cq,cqki,kl,cqlj->cij", ply.wdet, B, D, B)
        # each cell's own HRZ masses (its share of the assembled nodal masses)
        pts, wts = compat.quadrature_rule(2 * ply.degree)
        phi = compat.lagrange_tabulate(ply.degree, pts, 0)[0]
        share = np.einsum("q,qn->n", wts, phi ** 2)
        share = share / share.sum()
        area = ply.wdet.sum(axis=1)
        me = ply.mass_scaling * ply.areal_density * area[:, None] * share[None, :]
        minv = 1.0 / np.sqrt(np.repeat(me, 2, axis=1))
        A = K * minv[:, :, None] * minv[:, None, :]
        lam_max = float(np.max(np.linalg.eigvalsh(A)[:, -1]))
        nodes = compat.geometry_cell_nodes(ply.msh)[:nc]
        xy = ply.msh.geometry.x[:, :2][nodes]
        e = [xy[:, (i + 1) % 3] - xy[:, i] for i in range(3)]
        two_area = np.abs(e[0][:, 0] * e[1][:, 1] - e[0][:, 1] * e[1][:, 0])
        longest = np.max(np.stack([np.linalg.norm(v, axis=1) for v in e]), axis=0)
        min_alt = float(np.min(two_area / longest))
    lam_max = comm.allreduce(lam_max, op=_max_op())
    min_alt = comm.allreduce(min_alt, op=_min_op())
    c = np.sqrt(max(ply.law.C11, ply.law.C22) / (ply.areal_density * ply.mass_scaling))
    return {"critical": 2.0 / np.sqrt(lam_max) if lam_max > 0 else np.inf,
            "wave_speed_estimate": min_alt / c, "min_altitude": min_alt, "wave_speed": c}


def _max_op():
    from mpi4py import MPI
    return MPI.MAX


def _min_op():
    from mpi4py import MPI
    return MPI.MIN
