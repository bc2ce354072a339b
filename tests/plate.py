"""Linear verification helpers of the bending forms (static clamped plate, tangent stiffness):
the tests' own, not the solver's."""

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.model.discretisation import build_ply
from fenicsx_drape.physics.bending import bending_virtual_work, curvature, facet_tags
from fenicsx_drape.physics.material import FabricLaw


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


def flat_ply(points, cells, comm=None):
    """A flat P2 ply of unit stiffnesses and density on the mesh (serial by default)."""
    comm = MPI.COMM_SELF if comm is None else comm
    return build_ply("bending", comm, points, cells, 2, FabricLaw(C11=1.0, C22=1.0), 1.0, 0.0)


def point_value(V, u_arr, comp, point):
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
    ply = flat_ply(points, cells)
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
    return point_value(V, w, 2, centre), {"n_cells": len(cells), "n_free": free.size,
                                            "asymmetry": asym, "ply": ply, "K": K, "w": w}

