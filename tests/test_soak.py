"""Long-run soak: 10⁵ (CI) and 10⁶ (slow) explicit steps of a free, undamped ply
vibrating in its membrane modes.

No external work is done after t = 0, so the solver's balance W_int + K = K₀ must hold to
round-off over the whole run (the discrete identity accumulated over a million steps). That
identity cannot see a law that pumps or leaks energy (W_int is the work of whatever force the
law returns), so the test also measures the energy *stored in the law's state*,
U = ½ Σ_q w_q S : E (E = ½(FᵀF − I), S the kernel's resultants; exact for the linear range
the 1e-3 mm/s vibration stays in), in the leapfrog invariant

    H_n = ½ v_{n−½}ᵀ M v_{n+½} + U(x_n),

which central differences conserve exactly for a linear conservative system (no O(Δt²)
oscillation even for the modes near ωΔt = 2 that random velocities excite). Drift = |mean H
over the last 2 % of the run − mean over the first 2 %| / K₀ < 0.1 %. (The assembled K = Σ Bᵀ D⁰ B of shell.membrane_stiffness_voigt
is no substitute for U here: for a safe step D⁰ carries the largest C12 over 0–60° (0.26 N/mm
for G1151), not the tangent C12(0) = 0.088 N/mm, so shear modes get the wrong energy and H
built on it wanders by ~10 %.)
"""

import numpy as np
import pytest
from mpi4py import MPI

from fenicsx_drape.physics.membrane import deformation_gradients
from fenicsx_drape.run import prepare
from fenicsx_drape.scene import validate

from test_stability import free_ply


@pytest.mark.parametrize("n_steps", [pytest.param(100_000, id="1e5"),
                                     pytest.param(1_000_000, id="1e6", marks=pytest.mark.slow)])
def test_free_vibration_energy_does_not_drift(n_steps):
    d = free_ply(1, 30.0)
    d["ply"][0]["size"] = [20.0, 10.0]
    scene = validate(d, "soak.toml")
    solver = prepare(scene, MPI.COMM_SELF, log=lambda *a, **k: None)
    st = solver.plies[0]
    m = st.ply.mass
    rng = np.random.default_rng(7)
    v0 = 1e-3 * rng.standard_normal(st.v.size)         # ~1e-3 mm/s: the law's linear range
    v0.reshape(-1, 3)[:, 2] = 0.0
    v0.reshape(-1, 3)[:, :2] -= v0.reshape(-1, 3)[:, :2].mean(axis=0)   # no net drift
    st.v[:] = v0
    K0 = 0.5 * float(np.sum(m * v0 * v0))
    every = 10
    K = np.empty(n_steps // every)
    H = np.empty(n_steps // every)
    ply = st.ply
    F = np.zeros((ply.wdet.size, 3, 2))
    U_prev = 0.0
    for i in range(n_steps):
        solver.advance()
        if i % every == 0:
            K[i // every] = 0.5 * float(np.sum(m * st.v * st.v))
            # leapfrog invariant with the law's own stored energy at t_n:
            # H_n = ½ v_{n−½}ᵀ M v_{n+½} + U(x_n),  U = ½ Σ_q w_q S : E,  E = ½(FᵀF − I)
            H[i // every] = 0.5 * float(np.sum(m * st.v_old * st.v)) + U_prev
        if (i + 1) % every == 0:
            deformation_gradients(ply.x, ply.cell_dofs, ply.dNdX, F)
            C = np.einsum("pki,pkj->pij", F, F)
            E11, E22, E12 = 0.5 * (C[:, 0, 0] - 1.0), 0.5 * (C[:, 1, 1] - 1.0), 0.5 * C[:, 0, 1]
            S = st.S
            U_prev = 0.5 * float(np.sum(ply.wdet.ravel() * (S[:, 0] * E11 + S[:, 1] * E22
                                                            + 2.0 * S[:, 2] * E12)))
    H = H[1:]                                         # H[0] has no U(x_0) sample yet
    w = len(H) // 50
    drift = abs(H[-w:].mean() - H[:w].mean()) / K0
    spread = np.ptp(H) / K0
    e = solver.energies()
    balance = abs(e["internal"] + e["kinetic"] - e["external"] - K0) / K0
    print(f"{n_steps} steps ({n_steps * solver.dt:.3g} s): energy drift {drift:.2e}, "
          f"spread {spread:.2e}; |W_int + K - K0| / K0 = {balance:.2e}; "
          f"<K>/K0 = {K.mean() / K0:.3f}")
    assert np.all(np.isfinite(H))
    assert 0.3 < K.mean() / K0 < 0.7                   # it really vibrates (energy exchange)
    assert drift < 1e-3
    assert balance < 1e-9
