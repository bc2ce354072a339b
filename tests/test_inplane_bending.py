"""In-plane (geodesic) yarn bending, fenicsx_drape.physics.inplane_bending: the numba force equals
dolfinx's assembly of ufl.derivative of the UFL energy; the energy of a sinusoidal in-plane
mode converges to the closed form ½ D_g ∫ (w'')² at O(h²); the force is objective; the
operator's largest eigenvalue stays under the step's bound; the scene key is checked.
"""

import re

import numpy as np
import pytest
from mpi4py import MPI
from scipy.integrate import dblquad

from fenicsx_drape.physics.inplane_bending import (IN_PLANE_LAMBDA_MAX_H4, NumbaInPlaneBending,
                                           UFLInPlaneBending, eigenvalue_bound)
from fenicsx_drape.physics.material import FabricLaw
from fenicsx_drape.model.plies import aligned_lattice, unstructured_mesh
from fenicsx_drape.scene import SceneError, validate
from fenicsx_drape.model.discretisation import build_ply, shortest_edge
from fenicsx_drape.physics.loads import rotation_matrix
from test_bending_numba import deformed

LAW = FabricLaw(C11=1e4, C22=8e3, c12_coeffs=np.array([0.088, -0.83, 2.92, -4.01, 2.03]),
                D11=10.5, D22=4.3, in_plane_bending_warp=7.0, in_plane_bending_weft=3.0)
SIZE = (40.0, 20.0)


def make_ply(kind, warp, h=4.0, law=LAW, size=SIZE, rho=6.3e-10, diagonals="one_way"):
    comm = MPI.COMM_SELF
    pts, cells = (aligned_lattice(size, (0.0, 0.0), warp, h, diagonals=diagonals)
                  if kind == "aligned" else unstructured_mesh(size, (0.0, 0.0), h))
    return build_ply("p", comm, pts, cells, 2, law, rho, warp)


def rough(X, seed):
    """A large smooth deformation (test_bending_numba.deformed: stretch, shear, bending, rigid
    motion) plus an in-plane wave and node noise, so that the yarns curve in the tangent plane
    and kink across the edges."""
    rng = np.random.default_rng(seed)
    y = deformed(X, seed)
    y += 0.3 * np.sin(0.3 * X[:, [0]] + 0.2 * X[:, [1]]) * rng.uniform(0.5, 1.0, (1, 3))
    return y + 0.05 * rng.standard_normal(y.shape)


@pytest.mark.parametrize("kind,warp", [("aligned", 30.0), ("aligned", 0.0), ("unstructured", 20.0)])
def test_numba_force_and_energy_equal_ufl(kind, warp):
    ply = make_ply(kind, warp)
    nb = NumbaInPlaneBending(ply)
    ub = UFLInPlaneBending(ply)
    for seed in (1, 2):
        ply.x[:] = rough(ply.X.reshape(-1, 3), seed).ravel()
        fn = nb.force().copy()
        fu = ub.force().copy()
        scale = np.abs(fu).max()
        assert scale > 1.0                                     # a real force
        assert np.abs(fn - fu).max() <= 1e-11 * scale
        assert nb.energy() == pytest.approx(ub.energy(), rel=1e-11)
        assert ub.energy() > 0.0


def test_force_is_objective_and_zero_for_rigid_motions():
    ply = make_ply("unstructured", 20.0)
    nb = NumbaInPlaneBending(ply)
    X = ply.X.reshape(-1, 3)
    Q = rotation_matrix([0.3, -1.0, 2.0], 2.2)
    c = np.array([5.0, -3.0, 11.0])
    # a rigidly moved flat ply: no curvature, no kink, no force
    ply.x[:] = (X @ Q.T + c).ravel()
    assert np.abs(nb.force()).max() < 1e-10
    # a deformed ply and the same rigidly moved: the force turns with it, the energy stays
    y = rough(X, 3)
    ply.x[:] = y.ravel()
    f0 = nb.force().reshape(-1, 3).copy()
    e0 = nb.energy()
    ply.x[:] = (y @ Q.T + c).ravel()
    f1 = nb.force().reshape(-1, 3)
    assert np.abs(f1 - f0 @ Q.T).max() <= 1e-11 * np.abs(f0).max()
    assert nb.energy() == pytest.approx(e0, rel=1e-12)


@pytest.mark.parametrize("kind,warp", [("aligned", 0.0), ("aligned", 30.0), ("unstructured", 0.0)])
def test_sinusoidal_in_plane_mode_converges_to_the_closed_form(kind, warp):
    """The warp turned in plane by w = δ sin(k s) across it (s along the warp, δ = 1e-4 mm,
    wavelength 20 mm): Π_g = ½ D_g ∫ (w'')² dA₀ = ½ D_g δ² k⁴ ∫ sin²(k s) dA₀ to first order,
    the weft (straight, unstretched) adds nothing. P2 C0-IP: error O(h²); measured 15 / 3.4 /
    0.8 % (0° lattice), 16 / 4.2 / 1.1 % (30° cut), 8 / 2.0 / 0.4 % (gmsh) at h = 4 / 2 / 1."""
    errors = []
    for h in (4.0, 2.0):
        ply = make_ply(kind, warp, h=h, rho=1.0)
        a = ply.a1
        X = ply.X.reshape(-1, 3)
        k, delta = 2.0 * np.pi / 20.0, 1e-4
        x = X.copy()
        x[:, :2] += delta * np.sin(k * (X[:, :2] @ a))[:, None] * np.array([-a[1], a[0]])
        ply.x[:] = x.ravel()
        nb = NumbaInPlaneBending(ply)
        nb.force()
        exact = 0.5 * LAW.in_plane_bending_warp * delta ** 2 * k ** 4 * dblquad(
            lambda y, xx: np.sin(k * (a[0] * xx + a[1] * y)) ** 2, 0, SIZE[0], 0, SIZE[1])[0]
        errors.append(abs(nb.energy() / exact - 1.0))
    assert errors[1] < 0.05
    assert errors[0] / errors[1] > 3.5                     # second order


@pytest.mark.parametrize("kind,warp,diagonals", [("aligned", 0.0, "one_way"),
                                                 ("aligned", 0.0, "centre"),
                                                 ("aligned", 45.0, "one_way"),
                                                 ("aligned", 30.0, "one_way"),
                                                 ("unstructured", 0.0, "one_way")])
def test_largest_eigenvalue_is_under_the_time_step_bound(kind, warp, diagonals):
    """K w = λ M w for the in-plane bending operator alone at the flat ply (dense tangent by
    central differences of the force, free edges, HRZ mass): symmetric, positive semidefinite,
    and λ_max ≤ eigenvalue_bound = IN_PLANE_LAMBDA_MAX_H4 (α/8) D_g/(ρ_A ℓ⁴) (the solver adds it
    to the membrane's λ). Measured λ_max ℓ⁴ ρ_A / D_g: 1.84e3 / 2.19e3 / 2.28e3 / 1.0e3 /
    1.37e3."""
    law = FabricLaw(C11=1e4, C22=8e3, c12_coeffs=np.array([0.088]),
                    in_plane_bending_warp=7.0, in_plane_bending_weft=7.0)
    ply = make_ply(kind, warp, h=2.0, law=law, size=(20.0, 10.0), rho=1.0, diagonals=diagonals)
    nb = NumbaInPlaneBending(ply)
    X = ply.X.copy()
    n = X.size
    K = np.zeros((n, n))
    eps = 1e-6
    for j in range(n):
        ply.x[:] = X
        ply.x[j] += eps
        fp = nb.force().copy()
        ply.x[j] -= 2 * eps
        K[:, j] = (fp - nb.force()) / (2 * eps)
    assert np.abs(K - K.T).max() <= 1e-7 * np.abs(K).max()
    s = 1.0 / np.sqrt(ply.mass)
    lam = np.linalg.eigvalsh(0.5 * (K + K.T) * np.outer(s, s))
    bound = eigenvalue_bound(ply, MPI.COMM_SELF)
    ratio = lam[-1] * shortest_edge(ply, MPI.COMM_SELF) ** 4 / 7.0
    print(f"{kind} {warp}° {diagonals}: λ_max ℓ⁴ ρ/D_g = {ratio:.4g} "
          f"(bound {IN_PLANE_LAMBDA_MAX_H4:.4g})")
    assert lam[0] > -1e-8 * lam[-1]
    assert lam[-1] <= bound
    assert lam[-1] >= 0.3 * bound                           # a bound, not a wild guess


def _scene(in_plane, degree=None):
    mesh = {"kind": "aligned", "size": 10.0}
    if degree is not None:
        mesh["degree"] = degree
    return {"scene": {"name": "ip"},
            "material": {"m": {"areal_density": 6.3e-10, "thickness": 1.3, "C11": 100.0,
                               "C22": 100.0, "C12": [0.088], "in_plane_bending": in_plane}},
            "ply": [{"name": "p", "material": "m", "size": [40.0, 20.0], "mesh": mesh}],
            "solver": {"end_time": 1e-3}, "output": {"frames": 0}}


def test_scene_key_in_plane_bending():
    s = validate(_scene(10.0), "ip.toml")
    assert s.materials["m"].in_plane_bending == (10.0, 10.0)
    assert s.plies[0].mesh.degree == 2                     # P2 by default, as for bending
    s = validate(_scene([4.0, 0.0]), "ip.toml")
    assert s.materials["m"].in_plane_bending == (4.0, 0.0)
    for bad, what in (([-1.0, 2.0], ">= 0"), ("stiff", "a number or"), ([1.0], "a number or")):
        with pytest.raises(SceneError, match=what):
            validate(_scene(bad), "ip.toml")
    # degree 1: the P1 hinges' in-plane bending (tests/test_yarn_inplane_bending.py)
    assert validate(_scene(10.0, degree=1), "ip.toml").plies[0].mesh.degree == 1


def compressed_ply(stretch, in_plane, h=1.25, n=20):
    """test_stability.stretched_ply with the warp compressed, on a P2 lattice of size h, with
    in-plane yarn bending D_g = ``in_plane``: (solver, X, x, f about the frozen state)."""
    from test_stability import stretched_ply
    return stretched_ply(stretch, "warp", n=n, degree=2, mesh_size=h, in_plane_bending=in_plane)


@pytest.mark.parametrize("half_waves", [2, 8])
def test_in_plane_bending_restores_the_stability_of_short_modes_of_a_compressed_yarn(half_waves):
    """The warp compressed beyond the shear stiffness (λ = 0.998: N = C ln λ = −0.200 N/mm,
    C12 + N = −0.112 N/mm: without in-plane bending every in-plane turning mode of it is
    unstable, test_stability.py). For v = sin(k ξ) across the warp, k = π m/L, the second
    variation of the internal work becomes

        v·K·v = [(C12 + N)/λ k² + D_g k⁴/λ⁴] A/2      (∫ cos² = ∫ sin² = A/2 over m half-waves)

    (D_g κ_g² with κ_g = v''/λ² per current length, integrated over the reference area), so
    with D_g = 2 N·mm the long mode (m = 2, 60 mm wavelength) stays unstable and the short one
    (m = 8, 15 mm) is stable: the instability keeps a width, √(D_g/|C12 + N|) ≈ 4 mm, set by
    the material, no longer by the cells. Measured: m = 2 within 0.2 %; m = 8 the in-plane
    bending part 2.4 % above D_g k⁴/λ⁴ A/2 — the O(h²) error of P2 at 12 cells per wavelength
    (test_sinusoidal_in_plane_mode_converges_to_the_closed_form: 0.8 % at 20, from above)."""
    stretch, Dg, L, W = 0.998, 2.0, 60.0, 30.0
    C, C12 = 0.01 * 10000.0, 0.088
    N = C * np.log(stretch)
    k = np.pi * half_waves / L
    expected = ((C12 + N) / stretch * k ** 2 + Dg * k ** 4 / stretch ** 4) * L * stretch * W / 2
    results = {}
    for in_plane in (0.0, Dg):
        solver, X, x0, force = compressed_ply(stretch, in_plane)
        v = np.zeros_like(X)
        v[:, 1] = np.sin(k * X[:, 0])
        v = v.ravel()
        eps = 1e-4
        results[in_plane] = v @ (force(x0 + eps * v) - force(x0 - eps * v)) / (2 * eps)
    print(f"m = {half_waves}: v·K·v = {results[Dg]:.5g} (expected {expected:.5g}), "
          f"without in-plane bending {results[0.0]:.5g}")
    assert results[0.0] < 0.0                                  # unstable without it
    bending_part = Dg * k ** 4 / stretch ** 4 * L * stretch * W / 2
    assert results[0.0] == pytest.approx(expected - bending_part, rel=0.01)
    assert results[Dg] - results[0.0] == pytest.approx(bending_part, rel=0.04)
    assert (results[Dg] > 0.0) == (half_waves == 8)


def test_divergence_message_gives_the_shortest_wave_that_can_grow():
    """With in-plane bending the report of a yarn compressed beyond C12 names the shortest
    in-plane wave that can still grow, 2π √(D_g/|C12 + N|) (the mode above: 26.6 mm for
    D_g = 2 N·mm, C12 + N = −0.112 N/mm)."""
    solver, X, x0, force = compressed_ply(0.998, 2.0, h=5.0, n=5)
    force(x0)
    report = solver.in_plane_stability_report()
    margin = 0.088 + 100.0 * np.log(0.998)
    m = re.search(r"its warp carries .* in_plane_bending = 2 N·mm only in-plane waves longer "
                  r"than 2π√\(D_g/\|C12 \+ N\|\) = ([0-9.]+) mm can grow", report)
    assert m, report
    assert float(m.group(1)) == pytest.approx(2 * np.pi * np.sqrt(2.0 / -margin), rel=2e-3)


def test_fused_cell_term_in_the_material_pass_equals_the_separate_loops():
    """With out-of-plane bending, the solver adds the in-plane cell term in the material
    kernel's pass (kernels.shell_forces, one scatter with the bending cell term) and the facet
    terms in the bending facet loop (NumbaBending.force(in_plane=…)): the internal force equals
    the one with the separate in-plane loops (NumbaInPlaneBending.force()), and the UFL
    definition, to round-off."""
    from fenicsx_drape.run import prepare
    from test_stability import MATERIAL, frozen_force
    mat = dict(MATERIAL, D11=10.5, D22=4.3, in_plane_bending=[7.0, 3.0])
    data = {"scene": {"name": "fused"}, "material": {"G1151": mat},
            "ply": [{"name": "p", "material": "G1151", "size": [40.0, 20.0], "warp_angle": 30.0,
                     "mesh": {"kind": "aligned", "size": 4.0}}],
            "solver": {"end_time": 1e-3, "progress_interval": 0.0,
                       "tension_stiffness_scaling": 0.01},
            "output": {"frames": 0}}
    solver = prepare(validate(data, "fused.toml"), MPI.COMM_SELF, log=lambda *a, **k: None)
    st = solver.plies[0]
    in_plane_term, bending = st.term("in-plane bending"), st.term("bending")
    assert st.term("membrane").yarns[0].shape == (2, 2)   # the fused path is the one in use
    assert in_plane_term.in_plane.facets is bending.bend.interior   # one set of facet tables
    X = st.ply.X.reshape(-1, 3)
    for s in np.linspace(0.0, 1.0, 6)[1:]:               # a deformation through the law
        st.ply.x[:] = (X + s * (rough(X, 4) - X)).ravel()
        st.internal_force()
    force = frozen_force(st)
    x = st.ply.x.copy()
    fused = force(x)
    in_plane_term.fuse(False)                             # the separate in-plane loops
    separate = force(x)
    ufl_in_plane = UFLInPlaneBending(st.ply)
    in_plane = in_plane_term.in_plane.force().copy()
    scale = np.abs(separate).max()
    assert np.abs(in_plane).max() > 1e-3 * scale            # the term is really there
    assert np.abs(fused - separate).max() <= 1e-12 * scale
    assert np.abs(in_plane - ufl_in_plane.force()).max() <= 1e-11 * np.abs(in_plane).max()


def test_fused_facet_loop_equals_the_bending_and_in_plane_facet_loops():
    """inplane_bending.bending_and_in_plane_facet_forces (one loop over the interior facets for
    both terms) adds the same force as bending_kernel.interior_facet_forces followed by
    in_plane_facet_forces, and returns the same facet energy, with and without the
    symmetrising term, on a rough deformed ply carrying moments."""
    from fenicsx_drape.physics.bending import NumbaBending, interior_facet_forces
    from fenicsx_drape.physics.inplane_bending import (bending_and_in_plane_facet_forces,
                                               in_plane_facet_forces)
    ply = make_ply("unstructured", 20.0)
    bend = NumbaBending(ply)
    ipb = NumbaInPlaneBending(ply, interior_facets=bend.interior)
    ply.x[:] = rough(ply.X.reshape(-1, 3), 5).ravel()
    rng = np.random.default_rng(0)
    M = bend.point_moments
    M[:] = rng.uniform(-0.5, 0.5, M.shape)
    fi = bend.interior
    dofs, grad, pd2, mq, mw = bend.interior_facet_arrays
    for sym in (0.5, 0.0):
        separate = np.zeros(ply.x.size)
        interior_facet_forces(ply.x, dofs, grad, pd2, mq, mw, fi.nu, fi.w, fi.h, M, bend.alpha,
                              bend.D_bar, sym, separate, bend.facet_block)
        scale_b = np.abs(separate).max()
        e_sep = in_plane_facet_forces(ply.x, ipb.fdofs, ipb.fgrad, ipb.fpA, fi.nu, fi.w, fi.h,
                                      ipb.yarnA, ipb.yarnD, ipb.alpha, separate)
        fused = np.zeros(ply.x.size)
        e_fused = bending_and_in_plane_facet_forces(
            ply.x, dofs, grad, pd2, mq, mw, fi.nu, fi.w, fi.h, M, bend.alpha, bend.D_bar, sym,
            ipb.fpA, ipb.yarnA, ipb.yarnD, fused)
        scale = np.abs(separate).max()
        assert scale_b > 1e-2 * scale and abs(e_sep) > 0.0    # both terms really there
        assert np.abs(separate - fused).max() <= 1e-12 * scale
        assert e_fused == pytest.approx(e_sep, rel=1e-12)
    with pytest.raises(ValueError, match="same interior facet tables"):
        bend.force(in_plane=NumbaInPlaneBending(ply))        # its own (equal) tables: refused
