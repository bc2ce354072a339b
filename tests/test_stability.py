"""Stability limit of the explicit step (issue 6): a time-step sweep of the whole solver against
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

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from mpi4py import MPI

from fenicsx_drape.run import prepare
from fenicsx_drape.scene import validate
from fenicsx_drape.shell import membrane_element_stiffness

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
    """DESIGN §6 / issue 6: the demo scenes run stably at 0.95 of the estimated critical step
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
