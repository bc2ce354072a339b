r"""A ply discretised on its flat reference: mesh, position space, cell tables, lumped mass.

Each ply is flat in its reference: a 2D mesh with coordinates X = (X1, X2) and a 3-component
position field x(X) in Lagrange degree 1 or 2 (docs/method.md §2). The cell loops of the force
terms read the tables made here once: the basis gradients ∇φ_i and weights w_q |det J| at the
quadrature points (the element's degree: P1 one point, P2 three), and for P2 plies with bending
the constant second derivatives φ_i,αβ of each straight cell.

Lumped mass (docs/method.md §6): HRZ, i.e. per cell the diagonal of the consistent mass matrix
scaled to the cell's mass ρ_A A_e, which is the row sum for P1 and keeps every P2 node positive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dolfinx import fem
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.physics.material import FabricLaw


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
    yarns: object | None = None        # P1 bending plies: this rank's yarn hinges (model.yarn_layout)
    in_plane_yarns: object | None = None   # P1 plies with in-plane yarn bending: its hinges (idem)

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
    if law.D12 > 0.0 and degree != 2:
        raise ValueError(f"ply '{name}': twist (D12 > 0) needs element degree 2 (P2 C0 "
                         f"interior penalty, docs/method.md §4), got degree {degree}")
    if (law.has_bending or law.has_in_plane_bending) and degree == 2:
        d2 = reference_second_derivatives(msh, degree, n_cells)
    return PlyDiscretisation(name=name, msh=msh, V=V, degree=degree, x_fn=x_fn, f_fn=f_fn,
                             X=X.ravel().copy(), mass=mass, n_owned=compat.num_owned_dofs(V),
                             cell_dofs=cdofs, dNdX=dNdX, wdet=wdet, quad_points=qpts, a1=a1, a2=a2,
                             law=law, areal_density=areal_density, mass_scaling=mass_scaling,
                             d2NdX2=d2)



def triangle_shape(P: np.ndarray) -> tuple:
    """(shortest altitude, shortest edge) of each triangle with vertices P (n, 3, 3):
    h = 2A / (longest edge), 2A = |(P₁ − P₀) × (P₂ − P₁)|."""
    e = [P[:, (i + 1) % 3] - P[:, i] for i in range(3)]
    two_area = np.linalg.norm(np.cross(e[0], e[1]), axis=1)
    lengths = np.stack([np.linalg.norm(v, axis=1) for v in e])
    return two_area / lengths.max(axis=0), lengths.min(axis=0)



def shortest_edge(ply: PlyDiscretisation, comm) -> float:
    """ℓ_min: the shortest reference cell edge of the ply over all ranks."""
    nc = ply.cell_dofs.shape[0]
    l_min = np.inf
    if nc:
        nodes = compat.geometry_cell_nodes(ply.msh)[:nc]
        l_min = float(triangle_shape(ply.msh.geometry.x[nodes])[1].min())
    return comm.allreduce(l_min, op=MPI.MIN)
