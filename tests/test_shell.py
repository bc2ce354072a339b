"""The membrane discretisation: fast path = UFL form, lumped mass, stable time step.

The UFL form ∫ (F S) : ∇δx dA₀ assembled by dolfinx is the definition of the internal force;
the hand-written numba loop must give the same vector to round-off (1e-12), for P1 and P2.
"""

import numpy as np
import pytest
import ufl
from mpi4py import MPI

from fenicsx_drape import compat
from fenicsx_drape.physics.membrane import (UFLMembrane, deformation_gradients, law_block,
                                            membrane_forces, stable_time_step)
from fenicsx_drape.physics.material import FabricLaw
from fenicsx_drape.model.plies import aligned_lattice, unstructured_mesh
from fenicsx_drape.model.discretisation import build_ply

G1151 = FabricLaw(C11=1e4, C22=1e4, c12_coeffs=np.array([0.088, -0.83, 2.92, -4.01, 2.03]))
RHO = 6.3e-10


def make_ply(degree, kind="aligned", warp=30.0, size=(40.0, 20.0), h=4.0):
    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        pts, cells = (aligned_lattice(size, (0.0, 0.0), warp, h) if kind == "aligned"
                      else unstructured_mesh(size, (0.0, 0.0), h))
    else:
        pts, cells = np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64)
    return build_ply("p", comm, pts, cells, degree, G1151, RHO, warp)


def deform(ply):
    """A smooth, large, genuinely 3D deformation (stretch, shear, bending, rotation)."""
    X = ply.X.reshape(-1, 3)
    x = ply.x.reshape(-1, 3)
    x[:, 0] = 1.02 * X[:, 0] + 0.25 * X[:, 1] + 1e-3 * X[:, 1] ** 2
    x[:, 1] = 0.97 * X[:, 1] - 0.05 * X[:, 0]
    x[:, 2] = 0.01 * X[:, 0] ** 2 - 0.02 * X[:, 0] * X[:, 1]


def fast_force(ply, steps=3):
    """Run the fused kernel over a few increments to a deformed state; return (f, S)."""
    n = ply.n_points
    F_prev = np.zeros((n, 3, 2))
    F_prev[:, 0, 0] = F_prev[:, 1, 1] = 1.0
    state = np.zeros((n, 6))
    S = np.zeros((n, 3))
    gam = np.zeros(n)
    X = ply.X.copy()
    deform(ply)
    target = ply.x.copy()
    for k in range(1, steps + 1):
        ply.x[:] = X + k / steps * (target - X)
        f = ply.f_fn.x.array
        f[:] = 0.0
        membrane_forces(ply.x, ply.cell_dofs, ply.dNdX, ply.wdet, ply.a1, ply.a2, F_prev, state,
                        ply.law.params, ply.law.c12_data, S, gam, f, law_block())
    compat.scatter_reverse_add(ply.f_fn)
    return ply.f_fn.x.array.copy(), S


@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("kind", ["aligned", "unstructured"])
def test_fast_path_equals_ufl_form(degree, kind):
    ply = make_ply(degree, kind)
    f_fast, S = fast_force(ply)
    assert np.abs(S).max() > 1.0            # a real stress state, not a trivial one
    ufl_m = UFLMembrane(ply)
    ufl_m.set_stress(S)
    f_ufl = np.zeros_like(f_fast)
    ufl_m.force(f_ufl)
    n3 = 3 * ply.n_owned
    scale = MPI.COMM_WORLD.allreduce(np.abs(f_ufl[:n3]).max(), op=MPI.MAX)
    err = MPI.COMM_WORLD.allreduce(np.abs(f_fast[:n3] - f_ufl[:n3]).max(), op=MPI.MAX)
    assert err <= 1e-12 * scale


@pytest.mark.parametrize("degree", [1, 2])
def test_deformation_gradient_equals_ufl_expression(degree):
    ply = make_ply(degree)
    deform(ply)
    nc, nq = ply.wdet.shape
    F = np.zeros((nc * nq, 3, 2))
    deformation_gradients(ply.x, ply.cell_dofs, ply.dNdX, F)
    vals = compat.eval_expression(ufl.grad(ply.x_fn), ply.quad_points, ply.msh,
                                  np.arange(nc, dtype=np.int32))
    F_ufl = np.asarray(vals).reshape(nc, nq, 3, 2).reshape(-1, 3, 2)
    assert np.abs(F - F_ufl).max() < 1e-12 * np.abs(F_ufl).max()


@pytest.mark.parametrize("degree", [1, 2])
def test_lumped_mass_positive_and_total_exact(degree):
    ply = make_ply(degree, "unstructured")
    m = ply.mass.reshape(-1, 3)[:ply.n_owned, 0]
    total = MPI.COMM_WORLD.allreduce(m.sum(), op=MPI.SUM)
    assert MPI.COMM_WORLD.allreduce(m.min(), op=MPI.MIN) > 0.0
    assert total == pytest.approx(RHO * 40.0 * 20.0, rel=1e-12)


@pytest.mark.parametrize("degree", [1, 2])
def test_stable_step_bounds_the_global_highest_frequency(degree):
    """Power iteration on M⁻¹K (K from the law, linearised by a tiny increment) gives the
    global ω_max; the element-eigenvalue estimate must not exceed 2/ω_max and should be close."""
    comm = MPI.COMM_WORLD
    if comm.size > 1:
        pytest.skip("serial check")
    ply = make_ply(degree, "aligned", warp=0.0, size=(20.0, 10.0), h=2.5)
    info = stable_time_step(ply, comm)
    n = ply.n_points
    X = ply.X.copy()
    eps = 1e-7
    rng = np.random.default_rng(1)
    u = rng.standard_normal(X.size)
    u.reshape(-1, 3)[:, 2] = 0.0               # in-plane: the flat membrane has no out-of-plane K
    lam = 0.0
    for _ in range(300):
        u /= np.linalg.norm(u)
        F_prev = np.zeros((n, 3, 2))
        F_prev[:, 0, 0] = F_prev[:, 1, 1] = 1.0
        ply.x[:] = X + eps * u
        f = np.zeros_like(X)
        membrane_forces(ply.x, ply.cell_dofs, ply.dNdX, ply.wdet, ply.a1, ply.a2, F_prev,
                        np.zeros((n, 6)), ply.law.params, ply.law.c12_data, np.zeros((n, 3)),
                        np.zeros(n), f, law_block())
        Ku = f / eps
        w = Ku / ply.mass
        lam = float(np.dot(u, w))
        u = w
    dt_global = 2.0 / np.sqrt(lam)
    print(f"estimate {info['critical']:.4g} s, global {dt_global:.4g} s")
    assert info["critical"] <= dt_global * (1 + 1e-6)
    assert info["critical"] > 0.5 * dt_global
