"""Stability limit of the explicit step: a time-step sweep of the whole solver against
the exact critical step of the linearised membrane.

Reference (independent of the step loop): the flat, unstressed membrane linearises to
K u = Σ_e ∫ Bᵀ D B dA u (D the law's tangent, shell.membrane_element_stiffness), assembled
here with scipy — the global eigenvalue, against which the solver's element-by-element bound
is checked; central differences with the lumped mass M are stable
iff Δt ≤ 2/ω_max, ω_max² = λ_max(M^{-½} K M^{-½}) (eigsh). The sweep runs the real solver
(fibre-frame law, fast kernel, its own mass) from a tiny random velocity for a fixed number of
steps at Δt = f · Δt_exact and measures the energy growth: bounded below f = 1, exponential
above. The solver's own estimate (element eigenvalues) must be at or below Δt_exact.
"""

import re

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from mpi4py import MPI

from fenicsx_drape.run import prepare
from fenicsx_drape.scene import validate
from fenicsx_drape.physics.material import in_plane_stability_margin
from fenicsx_drape.physics.membrane import membrane_element_stiffness
from fenicsx_drape.solver.time_step import current_stable_time_step, follow_stable_step

MATERIAL = {"areal_density": 6.3e-10, "thickness": 1.3, "C11": 10000.0, "C22": 10000.0,
            "C12": [0.088, -0.83, 2.92, -4.01, 2.03], "D11": 0.0, "D22": 0.0}


def free_ply(degree, warp):
    return {"scene": {"name": "sweep"}, "material": {"G1151": dict(MATERIAL)},
            "ply": [{"name": "p", "material": "G1151", "size": [30.0, 20.0],
                     "origin": [0.0, 0.0], "warp_angle": warp,
                     "mesh": {"kind": "aligned", "size": 5.0, "degree": degree}}],
            "solver": {"end_time": 1e-3, "progress_interval": 0.0},
            "output": {"frames": 0}}


def exact_critical_step(ply) -> float:
    """2/ω_max of the assembled linear membrane (in-plane dofs, lumped mass), by eigsh."""
    Ke = membrane_element_stiffness(ply)         # the element matrices, assembled here
    nc, nd = ply.cell_dofs.shape
    dofs = np.stack([2 * ply.cell_dofs, 2 * ply.cell_dofs + 1], axis=-1).reshape(nc, -1)
    n = 2 * (ply.X.size // 3)
    rows = np.repeat(dofs, 2 * nd, axis=1).ravel()
    cols = np.tile(dofs, (1, 2 * nd)).ravel()
    K = sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(n, n))
    m = ply.mass.reshape(-1, 3)[:, :2].ravel()
    s = sp.diags(1.0 / np.sqrt(m))
    lam = spla.eigsh(s @ K @ s, k=1, which="LA", return_eigenvectors=False)[0]
    return 2.0 / np.sqrt(lam)


def energy_growth(scene, dt, n_steps=3000, seed=3):
    """max kinetic energy over the last third of the run / initial one, from a random in-plane
    velocity of 1e-6 mm/s (linear regime)."""
    solver = prepare(scene, MPI.COMM_SELF, log=lambda *a, **k: None)
    solver.dt = dt
    st = solver.plies[0]
    rng = np.random.default_rng(seed)
    v0 = 1e-6 * rng.standard_normal(st.v.size)
    v0.reshape(-1, 3)[:, 2] = 0.0
    st.v[:] = v0
    m = st.ply.mass
    k0 = 0.5 * np.sum(m * v0 ** 2)
    kmax = 0.0
    for i in range(n_steps):
        solver.advance()
        if not np.all(np.isfinite(st.v)):
            return np.inf
        if i > 2 * n_steps // 3:
            kmax = max(kmax, 0.5 * float(np.sum(m * st.v ** 2)))
    return kmax / k0


@pytest.mark.parametrize("degree, warp", [(1, 0.0), (1, 30.0), (2, 45.0)])
def test_time_step_sweep_finds_the_exact_critical_step(degree, warp):
    scene = validate(free_ply(degree, warp), "sweep.toml")
    solver = prepare(scene, MPI.COMM_SELF, log=lambda *a, **k: None)
    ply = solver.plies[0].ply
    dt_exact = exact_critical_step(ply)
    dt_est = solver.dt_info["critical"]
    growth = {f: energy_growth(scene, f * dt_exact) for f in (0.98, 1.03)}
    print(f"P{degree} {warp}°: estimate / exact = {dt_est / dt_exact:.4f}; "
          f"K growth at 0.98: {growth[0.98]:.3g}, at 1.03: {growth[1.03]:.3g}")
    # the estimate is safe and not far below the exact limit
    assert dt_est <= dt_exact * (1 + 1e-9)
    assert dt_est > 0.6 * dt_exact
    # the real loop is stable just below the exact step and blows up just above it
    assert growth[0.98] < 10.0
    assert growth[1.03] > 1e6


def _blows_up(scene, factor, n_steps, v_ref=None):
    """Run n_steps at Δt = factor · (the solver's estimated critical step); returns (blew up,
    max |v|). 'Blew up': non-finite, or max |v| beyond 1e4 × the reference run's."""
    solver = prepare(scene, MPI.COMM_SELF, log=lambda *a, **k: None)
    solver.dt = factor * solver.dt_info["critical"]
    vmax = 0.0
    for _ in range(n_steps):
        solver.advance()
        for st in solver.plies:
            if not np.all(np.isfinite(st.v)):
                return True, np.inf
            vmax = max(vmax, float(np.abs(st.v).max()))
    return (v_ref is not None and vmax > 1e4 * v_ref), vmax


@pytest.mark.parametrize("scene_file, sets, n_steps", [
    ("demos/bias_extension.toml", ["material.G1151.C11=1000.0", "material.G1151.C22=1000.0",
                                   "ply.0.mesh.size=5.0"], 3000),
    ("demos/cantilever_warp.toml", [], 3000),
], ids=["bias-extension", "cantilever"])
def test_demo_scenes_stable_at_the_estimate_and_onset_measured(scene_file, sets, n_steps):
    """docs/method.md §6: the demo scenes run stably at 0.95 of the estimated critical step
    (the membrane element-eigenvalue bound; for bending plies the bending estimate of
    bending.bending_time_step, an estimate, not a bound), and the measured onset of
    instability (bisection on Δt/Δt_est over 3000 steps from the scene's own start) lies at or
    above the estimate: measured / estimated critical step ≥ 1 is what makes safety 0.9 safe."""
    from fenicsx_drape.scene import load_scene

    scene = load_scene(scene_file, sets + ["solver.progress_interval=0.0", "output.frames=0"])
    stable, v_ref = _blows_up(scene, 0.95, n_steps)
    assert not stable and np.isfinite(v_ref) and v_ref > 0.0
    lo, hi = 0.95, 4.0
    assert _blows_up(scene, hi, n_steps, v_ref)[0], "no instability found below 4x the estimate"
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        if _blows_up(scene, mid, n_steps, v_ref)[0]:
            hi = mid
        else:
            lo = mid
    print(f"{scene_file}: measured / estimated critical step = {lo:.3f} .. {hi:.3f}")
    assert lo >= 1.0


# --- the step of the deformed ply (time_step.follow_stable_step) ------------------------------

def sheared_bending_ply(diagonals, warp):
    """A free 60 x 60 mm G1151 ply with D × 4 and tension-stiffness scaling 0.01 (the stiff
    wrinkle scene's law), 7.5 mm P2 lattice."""
    mat = dict(MATERIAL, D11=42.0, D22=17.2)
    data = {"scene": {"name": "sheared"}, "material": {"G1151": mat},
            "ply": [{"name": "p", "material": "G1151", "size": [60.0, 60.0],
                     "origin": [0.0, 0.0], "warp_angle": warp,
                     "mesh": {"kind": "aligned", "size": 7.5, "degree": 2,
                              "diagonals": diagonals}}],
            "solver": {"end_time": 1e-3, "progress_interval": 0.0,
                       "tension_stiffness_scaling": 0.01},
            "output": {"frames": 0}}
    return prepare(validate(data, "sheared.toml"), MPI.COMM_SELF, log=lambda *a, **k: None)


def frozen_force(st):
    """f(x) of a ply about its present state: the law's state (and, for bending plies, the
    curvature and moments) is reset to the present one before every evaluation, so that f is
    the tangent's force about it, not a further step of the law."""
    names = ["F_prev", "S", "state", "gamma"] + (["kappa", "M"] if st.bending else [])
    frozen = {name: getattr(st, name).copy() for name in names}

    def force(x):
        for name in names:
            getattr(st, name)[:] = frozen[name]
        st.ply.x[:] = x
        st.internal_force()
        return st.f_int.copy()

    return force


def shear_through_the_law(solver, gamma, n=40):
    """Shear the ply by γ in its fibre frame (warp fixed, weft turned by γ, yarn lengths kept)
    in n increments through the law, then freeze that state; returns f(x) with the law's state
    reset to the frozen one before every evaluation (the tangent about the sheared state)."""
    st = solver.plies[0]
    p = st.ply
    X = p.X.reshape(-1, 3).copy()
    a1, a2 = np.array([*p.a1, 0.0]), np.array([*p.a2, 0.0])
    for s in np.linspace(0.0, 1.0, n + 1)[1:]:
        g = s * gamma
        F = np.eye(3) + np.outer(np.sin(g) * a1 + (np.cos(g) - 1.0) * a2, a2)
        p.x[:] = (X @ F.T).ravel()
        st.internal_force()
    force = frozen_force(st)
    x0 = p.x.copy()
    force(x0)                                   # leaves the ply in the sheared state
    return x0, force


def measured_critical_step(solver, x0, force, eps=1e-6):
    """2/ω_max of the solver's own internal force linearised about x0: K by central
    differences column by column, λ_max(M^{-½} K M^{-½}) by a dense symmetric eigensolve."""
    m = solver.plies[0].ply.mass
    n = x0.size
    K = np.empty((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = eps
        K[:, j] = (force(x0 + d) - force(x0 - d)) / (2 * eps)
    force(x0)
    s = 1.0 / np.sqrt(m)
    A = s[:, None] * 0.5 * (K + K.T) * s[None, :]
    return 2.0 / np.sqrt(np.linalg.eigvalsh(A)[-1])


@pytest.mark.parametrize("diagonals, warp", [("one_way", 0.0), ("centre", 45.0)])
def test_stable_step_of_a_sheared_bending_ply(diagonals, warp):
    """Shear thins the cells across the yarns and raises the bending frequency: at 47° the
    highest frequency of the sheared ply (from its measured tangent, an independent reference)
    must stay at or above the solver's estimate for the current configuration
    (current_stable_time_step), which must not be wastefully low (≥ 0.5 of it); and, on the
    0° lattice, the step chosen at the flat reference (safety 0.9) is above the sheared ply's
    critical step, so a run that kept it would diverge (the wrinkle scene at D × 4 did)."""
    solver = sheared_bending_ply(diagonals, warp)
    flat = solver.dt_info["critical"]
    x0, force = shear_through_the_law(solver, 0.0, n=1)
    assert current_stable_time_step(solver.plies, solver.comm)[0] == pytest.approx(flat, rel=1e-9)
    x0, force = shear_through_the_law(solver, np.deg2rad(47.0))
    measured = measured_critical_step(solver, x0, force)
    estimate, limited_by = current_stable_time_step(solver.plies, solver.comm)
    print(f"{diagonals} {warp}°: flat estimate {flat:.4g}, sheared 47°: estimate {estimate:.4g} "
          f"({limited_by}), measured {measured:.4g}")
    assert estimate <= measured
    assert estimate >= 0.5 * measured
    if warp == 0.0:
        assert 0.9 * flat > measured
        assert "bending" in limited_by


@pytest.mark.parametrize("warp", [0.0, 45.0])
def test_deformed_element_stiffness_and_its_factored_eigenvalue(warp):
    """The stiffness of the deformed cells (membrane_element_stiffness, built from the factor
    G, K_e = GᵀG, with U = √(FᵀF) in closed form) against the definition written out point by
    point (U from an eigendecomposition of FᵀF, D = C11 t₁t₁ᵀ + C22 t₂t₂ᵀ + C12 s sᵀ with the
    yarns along U a⁰, K_e = Σ_q w_q det U Bᵀ D B with B of U⁻¹∇φ), on a ply sheared 30° and
    stretched; and the stable step, which takes the eigenvalue of the smaller G M⁻½ (G M⁻½)ᵀ,
    against the largest eigenvalue of M⁻½ K_e M⁻½ itself."""
    from fenicsx_drape import compat
    from fenicsx_drape.physics.membrane import stable_time_step

    solver = sheared_bending_ply("centre", warp)
    st = solver.plies[0]
    ply = st.ply
    shear_through_the_law(solver, np.deg2rad(30.0), n=10)
    F = st.F_prev * np.array([1.01, 0.995])[None, None, :]       # and a stretch of the axes
    nc, nq, nd, _ = ply.dNdX.shape
    law = ply.law
    c12 = max(float(np.max(law.c12(np.linspace(0.0, np.pi / 3, 61)))), 0.0)
    K = np.zeros((nc, 2 * nd, 2 * nd))
    for c in range(nc):
        for q in range(nq):
            Fq = F[c * nq + q]
            lam, Q = np.linalg.eigh(Fq.T @ Fq)
            U = Q @ np.diag(np.sqrt(lam)) @ Q.T
            g = ply.dNdX[c, q] @ np.linalg.inv(U)
            t1, t2 = U @ ply.a1, U @ ply.a2
            t1, t2 = t1 / np.linalg.norm(t1), t2 / np.linalg.norm(t2)
            v1 = np.array([t1[0] ** 2, t1[1] ** 2, t1[0] * t1[1]])
            v2 = np.array([t2[0] ** 2, t2[1] ** 2, t2[0] * t2[1]])
            sh = np.array([2 * t1[0] * t2[0], 2 * t1[1] * t2[1], t1[0] * t2[1] + t1[1] * t2[0]])
            D = law.C11 * np.outer(v1, v1) + law.C22 * np.outer(v2, v2) + c12 * np.outer(sh, sh)
            B = np.zeros((3, 2 * nd))
            B[0, 0::2], B[1, 1::2] = g[:, 0], g[:, 1]
            B[2, 0::2], B[2, 1::2] = g[:, 1], g[:, 0]
            K[c] += ply.wdet[c, q] * np.sqrt(np.prod(lam)) * B.T @ D @ B
    Ke = membrane_element_stiffness(ply, F)
    assert np.max(np.abs(Ke - K)) <= 1e-12 * np.max(np.abs(K))
    # the cells' HRZ masses as stable_time_step takes them: the assembled lumped masses are
    # their sums, and each cell's share is the same fraction for every cell of a mesh
    crit = stable_time_step(ply, MPI.COMM_SELF, F)["critical"]
    pts, wts = compat.quadrature_rule(2 * ply.degree)
    phi = compat.lagrange_tabulate(ply.degree, pts, 0)[0]
    share = np.einsum("q,qn->n", wts, phi ** 2)
    me = ply.mass_scaling * ply.areal_density * ply.wdet.sum(axis=1)[:, None] * (share / share.sum())[None, :]
    s = 1.0 / np.sqrt(np.repeat(me, 2, axis=1))
    lam_max = np.linalg.eigvalsh(K * s[:, :, None] * s[:, None, :])[:, -1].max()
    assert crit == pytest.approx(2.0 / np.sqrt(lam_max), rel=1e-12)


def test_follow_stable_step_lowers_the_step_and_still_ends_at_end_time():
    """With the ply sheared by 47°, follow_stable_step lowers Δt to safety · Δt_crit(now) and
    rounds it so that the remaining steps land on end_time; a second call changes nothing."""
    solver = sheared_bending_ply("one_way", 0.0)
    dt0 = solver.dt
    solver.time, solver.step = 0.4e-3, 10
    shear_through_the_law(solver, np.deg2rad(47.0))
    assert follow_stable_step(solver)
    crit = current_stable_time_step(solver.plies, solver.comm)[0]
    assert solver.dt < dt0
    assert solver.dt <= 0.9 * crit * (1 + 1e-12)
    assert solver.time + (solver.dt_info["steps"] - solver.step) * solver.dt == pytest.approx(
        solver.spec.end_time, rel=1e-12)
    assert not follow_stable_step(solver)
    assert solver.dt_info["changes"][0]["time_step"] == solver.dt


def test_a_collapsing_ply_stops_with_an_error_instead_of_crawling():
    """When the step would have to fall below solver.min_time_step_ratio of the first one, the
    run stops naming the limit, the ply and the place (here: 47° of shear with the ratio set to
    0.9, the sheared ply needs 0.55)."""
    from fenicsx_drape.errors import SolverError

    solver = sheared_bending_ply("one_way", 0.0)
    solver.spec.min_time_step_ratio = 0.9
    shear_through_the_law(solver, np.deg2rad(47.0))
    with pytest.raises(SolverError, match=r"ply 'p'.*near X = \(.*min_time_step_ratio = 0.9"):
        follow_stable_step(solver)


def stretched_ply(stretch, compressed_yarn, n=20, degree=1, mesh_size=5.0, in_plane_bending=0.0):
    """A free 60 x 30 mm P1 G1151 ply (tension-stiffness scaling 0.01: C11 = C22 = 100 N/mm,
    C12(0) = 0.088 N/mm, no bending), warp along x, one yarn stretched by λ = ``stretch``
    (λ < 1: compressed) in n increments through the law, the other left at its length; returns
    (solver, reference positions, the stretched positions, f(x) about that frozen state) as
    shear_through_the_law. ``degree``, ``mesh_size``, ``in_plane_bending`` (N·mm): the element
    degree, the lattice and the material's in-plane yarn bending (test_inplane_bending.py)."""
    mat = dict(MATERIAL, in_plane_bending=in_plane_bending)
    data = {"scene": {"name": "kink"}, "material": {"G1151": mat},
            "ply": [{"name": "p", "material": "G1151", "size": [60.0, 30.0], "origin": [0.0, 0.0],
                     "warp_angle": 0.0,
                     "mesh": {"kind": "aligned", "size": mesh_size, "degree": degree}}],
            "solver": {"end_time": 1e-3, "progress_interval": 0.0,
                       "tension_stiffness_scaling": 0.01},
            "output": {"frames": 0}}
    solver = prepare(validate(data, "kink.toml"), MPI.COMM_SELF, log=lambda *a, **k: None)
    st = solver.plies[0]
    p = st.ply
    X = p.X.reshape(-1, 3).copy()
    k = 0 if compressed_yarn == "warp" else 1
    for s in np.linspace(0.0, 1.0, n + 1)[1:]:
        x = X.copy()
        x[:, k] *= 1.0 + s * (stretch - 1.0)
        p.x[:] = x.ravel()
        st.internal_force()
    return solver, X, p.x.copy(), frozen_force(st)


@pytest.mark.parametrize("compressed_yarn", ["warp", "weft"])
@pytest.mark.parametrize("stretch", [1.002, 0.9995, 0.998])
def test_in_plane_shear_stiffness_of_a_stretched_ply_is_c12_plus_n(stretch, compressed_yarn):
    """A yarn carrying a resultant N (per current length; hypoelastic, exact: N = C ln λ)
    turns in plane against C12 + N: for the in-plane mode that turns that yarn,
    v = sin(π ξ/L) across it (ξ along the yarn), the second variation of the internal work is

        v·K·v = (C12 + N)/λ ∫ (∂v/∂ξ)² dA₀

    (shear: S12 = C12 γ, γ = v'/λ; geometric: S_ξξ v'², S_ξξ = N/λ), with the integral taken
    exactly on the P1 interpolant of v. So a compressed yarn with N < −C12 makes the ply lose
    in-plane stability (Rosen's shear-mode kink, σ_c = G): with no in-plane yarn bending in the
    model nothing sets the band's width, and the shortest waves, one cell wide, grow fastest —
    the shear band that collapsed the 5 mm D × 4 wrinkle run. For G1151 at C11 = 100 N/mm it
    takes a compression of only C12(0)/C11 = 0.09 %; here λ = 0.998 is beyond it (negative),
    0.9995 short of it, 1.002 in tension."""
    solver, X, x0, force = stretched_ply(stretch, compressed_yarn)
    st = solver.plies[0]
    k = 0 if compressed_yarn == "warp" else 1          # along the yarn; the mode moves across
    L = 60.0 if k == 0 else 30.0
    v = np.zeros_like(X)
    v[:, 1 - k] = np.sin(np.pi * X[:, k] / L)
    v = v.ravel()
    eps = 1e-4
    vKv = v @ (force(x0 + eps * v) - force(x0 - eps * v)) / (2 * eps)
    # ∫ (∂v_h/∂ξ)² dA₀ on the P1 interpolant: constant gradient per cell
    p = st.ply
    cells = p.cell_dofs
    Xc = X[cells][:, :, :2]                            # (n_cells, 3, 2)
    vc = v.reshape(-1, 3)[cells, 1 - k]
    J = np.stack([Xc[:, 1] - Xc[:, 0], Xc[:, 2] - Xc[:, 0]], axis=2)
    grad = np.linalg.solve(np.transpose(J, (0, 2, 1)),
                           np.stack([vc[:, 1] - vc[:, 0], vc[:, 2] - vc[:, 0]], axis=1)[..., None])[..., 0]
    area = 0.5 * np.abs(np.linalg.det(J))
    integral = float(np.sum(area * grad[:, k] ** 2))
    C, C12 = 0.01 * MATERIAL["C11"], MATERIAL["C12"][0]
    N = C * np.log(stretch)
    expected = (C12 + N) / stretch * integral
    print(f"{compressed_yarn} λ = {stretch}: N = {N:.4f} N/mm, v·K·v = {vKv:.6g}, "
          f"(C12 + N)/λ ∫v'² = {expected:.6g}")
    assert vKv == pytest.approx(expected, rel=5e-4)
    assert (vKv < 0.0) == (N < -C12)
    # the margin the divergence messages report, C12(|γ|) + min(N_warp, N_weft), on the
    # frozen state: the compressed yarn's C12 + N at every point (the other yarn carries 0)
    force(x0)
    margin = in_plane_stability_margin(st.state, st.gamma, st.ply.law)
    np.testing.assert_allclose(margin, C12 + min(N, 0.0), rtol=1e-6, atol=1e-9)


def test_divergence_message_names_a_yarn_compressed_beyond_c12():
    """solver.in_plane_stability_report: empty while every yarn is within C12 + N ≥ 0, and
    naming the ply, the yarn and the numbers once a yarn is compressed beyond it."""
    for stretch, unstable in [(0.9995, False), (0.998, True)]:
        solver, X, x0, force = stretched_ply(stretch, "weft")
        force(x0)
        report = solver.in_plane_stability_report()
        if unstable:
            assert re.search(r"in-plane stability is lost in ply 'p'.*its weft carries "
                             r"N = -0.2 N/mm.*C12\(0°\) = 0.088 N/mm.*at 100.0 % of", report), report
        else:
            assert report == ""


def test_closed_form_3x3_eigenvalue_is_the_largest_of_eigvalsh():
    """The Jacobi λ_max of a symmetric 3x3 matrix (membrane.largest_symmetric_eigenvalue_3x3,
    the P1 stable step's) against LAPACK's eigvalsh: random symmetric matrices, positive
    semi-definite ones of rank 1 and 2 (the shear-only law's cells), repeated eigenvalues and
    multiples of the identity, to 1e-12 of the matrix's size."""
    from fenicsx_drape.physics.membrane import largest_symmetric_eigenvalue_3x3

    rng = np.random.default_rng(7)
    cases = [rng.standard_normal((3, 3)) for _ in range(200)]
    cases = [0.5 * (a + a.T) for a in cases]
    for rank in (1, 2, 3):
        for _ in range(100):
            g = rng.standard_normal((3, rank)) * 10.0 ** rng.uniform(-3, 3, rank)
            cases.append(g @ g.T)
    q = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    cases += [q @ np.diag(d) @ q.T for d in ([2.0, 2.0, 1.0], [1.0, 2.0, 2.0], [3.0, 3.0, 3.0],
                                             [5.0, 0.0, 0.0], [1e-9, 1.0, 1.0])]
    cases += [4.2 * np.eye(3), np.zeros((3, 3))]
    for a in cases:
        ref = np.linalg.eigvalsh(a)[-1]
        got = largest_symmetric_eigenvalue_3x3(a.copy())
        assert abs(got - ref) <= 1e-12 * max(np.abs(a).max(), 1e-300), (a, got, ref)


@pytest.mark.parametrize("kind", ["aligned", "unstructured"])
def test_p1_stable_step_kernel_equals_the_element_eigenvalues(kind):
    """The compiled P1 bound (membrane.p1_largest_element_eigenvalue) equals the definition,
    the largest eigenvalue of every cell's H Hᵀ by numpy (largest_element_eigenvalue), to
    1e-12: at the reference and deformed (F = I plus a random part, every cell's own U, yarns
    and areas), with the ply's law and with the shear-only law of the implicit yarn tension
    (C11 = C22 = 0) and with C22 = C11 (where the two largest eigenvalues of an undeformed
    cell are equal), on a lattice at 30° and an unstructured mesh."""
    import dataclasses

    from fenicsx_drape.model.discretisation import build_ply
    from fenicsx_drape.model.plies import aligned_lattice, unstructured_mesh
    from fenicsx_drape.physics.material import FabricLaw
    from fenicsx_drape.physics.membrane import (largest_element_eigenvalue,
                                                p1_largest_element_eigenvalue, stable_time_step)

    law = FabricLaw(C11=1e4, C22=8e3, c12_coeffs=np.array([0.088, -0.83, 2.92, -4.01, 2.03]))
    pts, cells = (aligned_lattice((60.0, 40.0), (0.0, 0.0), 30.0, 5.0) if kind == "aligned"
                  else unstructured_mesh((60.0, 40.0), (0.0, 0.0), 5.0))
    ply = build_ply("p", MPI.COMM_SELF, pts, cells, 1, law, 6.3e-10, 30.0)
    assert ply.dNdX.shape[1:3] == (1, 3)
    rng = np.random.default_rng(3)
    F = np.zeros((ply.n_points, 3, 2))
    F[:, 0, 0] = F[:, 1, 1] = 1.0
    F += 0.2 * rng.standard_normal(F.shape)
    shear = dataclasses.replace(law, C11=0.0, C22=0.0)
    balanced = dataclasses.replace(law, C22=law.C11)  # undeformed cells: two equal eigenvalues
    for F_case in (None, F):
        for law_case in (None, shear, balanced):
            ref = largest_element_eigenvalue(ply, F_case, law_case)
            got = p1_largest_element_eigenvalue(ply, F_case, law_case)
            assert ref > 0.0
            assert abs(got - ref) <= 1e-12 * ref, (F_case is None, law_case, got, ref)
            crit = stable_time_step(ply, MPI.COMM_SELF, F_case, law_case)["critical"]
            assert crit == pytest.approx(2.0 / np.sqrt(ref), rel=1e-12)
