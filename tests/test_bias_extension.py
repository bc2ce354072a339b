"""Bias extension of a 150 x 50 mm ±45° specimen against the three-zone energy method (docs/verification.md).

Reference (tests/references.py, independent of the package): F·dd = A_A T(γ_A) dγ_A + A_B
T(γ_A/2) dγ_A/2 with T(γ) = cos γ ∫₀^γ C12 for the G1151 polynomial. Asserted:

- the reaction force within 3 % of the reference for 3° ≤ γ_A ≤ 30° (P1 and P2, aligned);
- halving C12 halves the force within 2 % (no membrane locking on the aligned lattice);
- the clamped zones C stay unsheared (< 1°) and the yarns inextensible (strain < 1e-3);
- the centre shear lies below γ_A and above 0.7 γ_A: a first-gradient membrane lets the free
  yarns curve, so the exact centre shear is below the three-zone value (docs/verification.md); it is
  reported, not forced to γ_A.

The quasi-static force is taken as the mean of the two clamps' reactions, which cancels the
specimen's own inertia to first order; the fixed clamp alone is asserted too. To keep CI short
the yarn tension stiffness is 1000 N/mm instead of 10000 (3x fewer explicit steps): the yarns
remain inextensible (checked) and the three-zone reference does not depend on it.
"""

import numpy as np
import pytest
from mpi4py import MPI

from references import bias_extension_force, bias_extension_gamma_A, c12_polynomial
from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene

H, W = 150.0, 50.0
D_END = 24.0
G1151_C12 = [0.088, -0.83, 2.92, -4.01, 2.03]


def run(degree=1, size=2.5, c12=G1151_C12, end_time=0.1):
    scene = load_scene("demos/bias_extension.toml", [
        f"ply.0.mesh.size={size}", f"ply.0.mesh.degree={degree}",
        f"material.G1151.C12={list(c12)}",
        "material.G1151.C11=1000.0", "material.G1151.C22=1000.0",
        f"clamp.moving.displacement=[{D_END}, 0.0, 0.0]", f"solver.end_time={end_time}",
        "solver.history_points=100", "solver.progress_interval=0.0", "output.frames=0"])
    solver = prepare(scene, log=lambda *a, **k: None)
    result = solver.run()
    h = result.history
    d = np.array([u[0] for u in h["clamp_displacement"]["moving"]])
    f_moving = np.array([r[0] for r in h["reactions"]["moving"]])
    f_fixed = -np.array([r[0] for r in h["reactions"]["fixed"]])
    centre = np.array([abs(p["shear_angle_deg"]) for p in h["probes"]["centre"]])
    return {"d": d, "moving": f_moving, "fixed": f_fixed, "mean": 0.5 * (f_moving + f_fixed),
            "centre": centre, "solver": solver}


@pytest.fixture(scope="module", params=[(1, 2.5), (2, 5.0)], ids=["P1-2.5mm", "P2-5mm"])
def aligned(request):
    return run(*request.param)


def window(res, lo=3.0, hi=30.0):
    gA = np.degrees(bias_extension_gamma_A(res["d"], H, W))
    return (gA >= lo) & (gA <= hi), gA


def test_force_follows_three_zone_energy_method(aligned):
    sel, gA = window(aligned)
    ref = bias_extension_force(aligned["d"][sel], H, W, c12_polynomial(G1151_C12))
    ratio_mean = aligned["mean"][sel] / ref
    ratio_fixed = aligned["fixed"][sel] / ref
    print("gamma_A", np.round(gA[sel][::10], 1), "\nF/F_ref", np.round(ratio_mean[::10], 4))
    assert sel.sum() > 30
    assert np.all(np.abs(ratio_mean - 1) < 0.03), f"worst {np.abs(ratio_mean - 1).max():.4f}"
    assert np.all(np.abs(ratio_fixed - 1) < 0.03), f"worst {np.abs(ratio_fixed - 1).max():.4f}"


def test_centre_shear_below_gamma_A(aligned):
    sel, gA = window(aligned)
    r = aligned["centre"][sel] / gA[sel]
    print("centre shear / gamma_A", np.round(r[::10], 3))
    assert np.all(r < 1.0) and np.all(r > 0.7)


def test_clamped_zones_unsheared_and_yarns_inextensible(aligned):
    st = aligned["solver"].plies[0]
    ply = st.ply
    comm = MPI.COMM_WORLD
    nc, nq = ply.wdet.shape
    from fenicsx_drape import compat
    nodes = compat.geometry_cell_nodes(ply.msh)[:nc]
    centroid = ply.msh.geometry.x[:, :2][nodes].mean(axis=1)
    margin = 2 * 2.5
    # zone C: triangles on each clamped edge with apex W/2 inside, shrunk by a margin
    dist_fixed = centroid[:, 0] + np.abs(centroid[:, 1] - W / 2)
    dist_moving = (H - centroid[:, 0]) + np.abs(centroid[:, 1] - W / 2)
    in_c = (dist_fixed < W / 2 - margin) | (dist_moving < W / 2 - margin)
    gam = np.degrees(np.abs(st.gamma.reshape(nc, nq))).max(axis=1)
    worst_c = comm.allreduce(gam[in_c].max() if in_c.any() else 0.0, op=MPI.MAX)
    assert comm.allreduce(int(in_c.sum())) > 10
    assert worst_c < 1.0, f"zone C shear {worst_c:.3f}°"
    strain = np.abs(st.state[:, [0, 4]]).max() / ply.law.C11     # [N]_g11, [N]_h22 over C
    assert comm.allreduce(strain, op=MPI.MAX) < 1e-3


def test_halving_C12_halves_the_force():
    """Locking check on the aligned lattice: the force scales with the shear stiffness."""
    full = run(1, 5.0, G1151_C12, end_time=0.14)
    half = run(1, 5.0, [0.5 * c for c in G1151_C12], end_time=0.14)
    sel, _ = window(full, 5.0, 30.0)
    ratio = half["mean"][sel] / full["mean"][sel]
    print("F(C12/2)/F(C12)", np.round(ratio[::10], 4))
    assert np.all(np.abs(ratio - 0.5) < 0.01)       # 2 % of 0.5
