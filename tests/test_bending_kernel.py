"""Bending in the numba kernel (docs/method.md §3, §4b): curvature, moment law, objectivity.

- κ = n·x,αβ from the kernel equals the UFL `bending.curvature(x)` evaluated by dolfinx
  (compat.eval_expression) to round-off (1e-10), P2, aligned and unstructured meshes;
- the membrane part of the fused kernel `shell_forces` equals `membrane_forces` (unchanged N);
- small curvature about the flat ply: M_ref = D⁰[κ] (D11 along the warp, D22 along the weft,
  M12 = 2 D12 κ12 in the fibre basis) at any warp angle;
- objectivity: after a deformation history, a large rigid rotation leaves κ, M and S unchanged.
"""

import numpy as np
import pytest
from mpi4py import MPI

from fenicsx_drape.physics import bending

from fenicsx_drape import compat
from fenicsx_drape.physics.membrane import cell_curvatures, law_block, membrane_forces, shell_forces
from fenicsx_drape.physics.material import STATE_SIZE, STATE_SIZE_BENDING, FabricLaw
from fenicsx_drape.model.plies import aligned_lattice, unstructured_mesh
from fenicsx_drape.model.discretisation import build_ply
from fenicsx_drape.physics.loads import rotation_matrix

LAW = FabricLaw(C11=1e4, C22=8e3, c12_coeffs=np.array([0.088, -0.83, 2.92, -4.01, 2.03]),
                D11=10.5, D22=4.3, D12=1.3)


def make_ply(kind="unstructured", warp=30.0, law=LAW):
    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        pts, cells = (aligned_lattice((40.0, 20.0), (0.0, 0.0), warp, 4.0) if kind == "aligned"
                      else unstructured_mesh((40.0, 20.0), (0.0, 0.0), 4.0))
    else:
        pts, cells = np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64)
    return build_ply("p", comm, pts, cells, 2, law, 6.3e-10, warp)


def deform(X, scale=1.0):
    x = np.empty_like(X)
    x[:, 0] = X[:, 0] + scale * (0.02 * X[:, 0] + 0.25 * X[:, 1] + 1e-3 * X[:, 1] ** 2)
    x[:, 1] = X[:, 1] + scale * (-0.03 * X[:, 1] - 0.05 * X[:, 0])
    x[:, 2] = scale * (0.01 * X[:, 0] ** 2 - 0.02 * X[:, 0] * X[:, 1] + 0.004 * X[:, 1] ** 2)
    return x


class Kernel:
    """The fused kernel's arrays for one ply, stepped through given positions."""

    def __init__(self, ply):
        n = ply.n_points
        self.ply = ply
        self.F_prev = np.zeros((n, 3, 2))
        self.F_prev[:, 0, 0] = self.F_prev[:, 1, 1] = 1.0
        self.kappa = np.zeros((n, 3))
        self.state = np.zeros((n, STATE_SIZE_BENDING))
        self.S = np.zeros((n, 3))
        self.M = np.zeros((n, 3))
        self.gamma = np.zeros(n)

    def step(self, x):
        p = self.ply
        p.x[:] = x
        f = np.zeros_like(p.x)
        shell_forces(p.x, p.cell_dofs, p.dNdX, p.d2NdX2, p.wdet, p.a1, p.a2, self.F_prev,
                     self.kappa, self.state, p.law.params, p.law.c12_data, p.law.bending_params,
                     self.S, self.M, self.gamma, f, np.zeros_like(f), False,
                     np.zeros((0, 2)), np.zeros(0), law_block())
        return f


@pytest.mark.parametrize("kind", ["aligned", "unstructured"])
def test_kernel_curvature_equals_ufl(kind):
    ply = make_ply(kind)
    X = ply.X.reshape(-1, 3)
    x = deform(X).ravel()
    k = Kernel(ply)
    k.step(x)
    nc = ply.cell_dofs.shape[0]
    pts, _ = compat.quadrature_rule(2)
    assert np.allclose(pts, ply.quad_points)
    vals = compat.eval_expression(bending.curvature(ply.x_fn), pts, ply.msh,
                                  np.arange(nc, dtype=np.int32)).reshape(nc, pts.shape[0], 2, 2)
    ku = np.stack([vals[..., 0, 0], vals[..., 1, 1], vals[..., 0, 1]], axis=-1).reshape(-1, 3)
    scale = MPI.COMM_WORLD.allreduce(np.abs(ku).max() if nc else 0.0, op=MPI.MAX)
    assert scale > 1e-3                       # a real curvature field
    err = MPI.COMM_WORLD.allreduce(np.abs(k.kappa - ku).max() if nc else 0.0, op=MPI.MAX)
    # κ = n·Σ x_i ∇²φ_i sums terms ~|x|/h² much larger than κ: round-off is ~1e-12 of κ
    # (measured 1.04e-12 on dolfinx 0.9), so 1e-10 is the round-off bound here
    assert err <= 1e-10 * scale, err / scale
    kc = np.zeros_like(k.kappa)
    cell_curvatures(ply.x, ply.cell_dofs, ply.dNdX, ply.d2NdX2, kc)
    assert np.abs(kc - k.kappa).max() <= 1e-12 * scale


def test_membrane_part_unchanged():
    """N, S, γ and the membrane force of the fused bending kernel equal the membrane kernel's."""
    ply = make_ply("aligned")
    X = ply.X.copy()
    target = deform(X.reshape(-1, 3)).ravel()
    kb = Kernel(ply)
    n = ply.n_points
    F_prev = np.zeros((n, 3, 2))
    F_prev[:, 0, 0] = F_prev[:, 1, 1] = 1.0
    state = np.zeros((n, STATE_SIZE))
    S = np.zeros((n, 3))
    gam = np.zeros(n)
    for s in (1 / 3, 2 / 3, 1.0):
        x = X + s * (target - X)
        fb = kb.step(x)
        fm = np.zeros_like(x)
        membrane_forces(ply.x, ply.cell_dofs, ply.dNdX, ply.wdet, ply.a1, ply.a2, F_prev, state,
                        ply.law.params, ply.law.c12_data, S, gam, fm, law_block())
    assert np.abs(S).max() > 1.0
    # to round-off, not to the bit: both loops are compiled with fastmath, and LLVM contracts
    # and reorders the two differently shaped loops in its own way
    print("S", np.abs(kb.S - S).max() / np.abs(S).max(), "gamma", np.abs(kb.gamma - gam).max(),
          "state", np.abs(kb.state[:, :6] - state).max() / np.abs(state).max(),
          "f", np.abs(fb - fm).max() / np.abs(fm).max())
    assert np.abs(kb.S - S).max() <= 1e-13 * np.abs(S).max()
    # γ in rad to 1e-13: 1.1e-14 measured on an AVX2 machine (2026-12-23), where the bound of
    # 1e-14 that earlier machines met failed
    assert np.abs(kb.gamma - gam).max() <= 1e-13
    assert np.abs(kb.state[:, :6] - state).max() <= 1e-13 * np.abs(state).max()
    assert np.abs(fb - fm).max() <= 1e-13 * np.abs(fm).max()


@pytest.mark.parametrize("warp", [0.0, 30.0, 90.0])
def test_small_curvature_moment(warp):
    """x = X + w e_z with a small quadratic w: M_ref = D⁰[κ] to O(w²)."""
    ply = make_ply("aligned", warp)
    X = ply.X.reshape(-1, 3)
    x = X.copy()
    eps = 1e-6
    x[:, 2] = eps * (0.5 * X[:, 0] ** 2 + 0.3 * X[:, 0] * X[:, 1] - 0.2 * X[:, 1] ** 2)
    k = Kernel(ply)
    k.step(x.ravel())
    kap = np.array([[1.0, 0.3], [0.3, -0.4]]) * eps      # w,αβ
    assert np.abs(k.kappa - [kap[0, 0], kap[1, 1], kap[0, 1]]).max() < 1e-6 * eps
    a1, a2 = ply.a1, ply.a2
    chi = np.array([[a1 @ kap @ a1, a1 @ kap @ a2], [a1 @ kap @ a2, a2 @ kap @ a2]])
    Mf = np.array([[LAW.D11 * chi[0, 0], 2 * LAW.D12 * chi[0, 1]],
                   [2 * LAW.D12 * chi[0, 1], LAW.D22 * chi[1, 1]]])
    T = np.stack([a1, a2], axis=1)                       # fibre basis → reference axes
    M = T @ Mf @ T.T
    want = np.array([M[0, 0], M[1, 1], M[0, 1]])
    assert np.abs(k.M - want).max() < 1e-5 * np.abs(want).max()


def test_rigid_rotation_objectivity():
    """Deform in 4 steps, then rotate the whole ply by a large rigid rotation in one step:
    κ, M (and S) are unchanged to round-off."""
    ply = make_ply("unstructured")
    X = ply.X.reshape(-1, 3)
    k = Kernel(ply)
    for s in (0.25, 0.5, 0.75, 1.0):
        x = deform(X, s)
        k.step(x.ravel())
    M0, K0, S0 = k.M.copy(), k.kappa.copy(), k.S.copy()
    assert np.abs(M0).max() > 1e-3
    for axis, angle in (([0.3, -1.0, 0.7], 2.1), ([1.0, 0.0, 0.0], np.pi), ([0, 1, 1], -1.0)):
        Q = rotation_matrix(axis, angle)
        k.step((x @ Q.T + [3.0, -1.0, 2.0]).ravel())
        assert np.abs(k.kappa - K0).max() < 1e-12 * np.abs(K0).max()
        assert np.abs(k.M - M0).max() < 1e-12 * np.abs(M0).max()
        assert np.abs(k.S - S0).max() < 1e-12 * np.abs(S0).max()
        x = x @ Q.T + [3.0, -1.0, 2.0]
