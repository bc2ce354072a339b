"""Picture frame (docs/verification.md): the boundary of a 0/90 ply follows the pinned-frame
map, the interior must shear uniformly to the frame angle γ (every point within 0.2°), and the
same must hold when the frame map is composed with a large rigid 3D rotation.

The frame's force is the closed form of the energy method (tests/references.py
picture_frame_force): a frame of side L pulled by d along its diagonal, cos θ = (√2 L + d)/(2L),
γ = 90° − 2θ, so dd = L sin θ dγ, and F dd = L² T(γ) dγ with the shear torque per reference
area T(γ) = cos γ ∫₀^γ C12: F = L T(γ)/sin θ, F_s = F/(2 cos θ) = L ∫₀^γ C12. The run's F
is measured from its nodal forces at rest at the end of the hold: the clamp's reactions
R_i = f_int,i on the frame nodes, through the frame mechanism's virtual displacement
δx_i = Q A'(γ)(X_i − c) δγ (virtual work Σ R_i·δx_i = F δd).

The frame map and the rotation come from tests/references.py, not from the package.
"""

import numpy as np
import pytest
from mpi4py import MPI

from references import (c12_polynomial, picture_frame_affine, picture_frame_angles,
                        picture_frame_displacement, picture_frame_force, rotation_3d)
from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene

GAMMA = np.radians(35.0)
L = 30.0


def frame_force(solver, gamma, Q=np.eye(3)):
    """F of the frame from the run: Σ R_i·∂x_i/∂γ over the clamped frame nodes divided by
    dd/dγ = L sin θ, with R_i = f_int,i − f_ext,i (at rest: no inertia) and
    ∂x_i/∂γ = Q A'(γ)(X_i − c) (A' by central difference of picture_frame_affine)."""
    st = solver.plies[0]
    (clamp,) = solver.clamps
    h = 1e-6
    dA = np.zeros((3, 3))
    dA[:2, :2] = (picture_frame_affine(gamma + h) - picture_frame_affine(gamma - h)) / (2 * h)
    nodes = clamp.nodes[clamp.owned]
    X = st.ply.X.reshape(-1, 3)[nodes]
    c = np.array([L / 2, L / 2, 0.0])
    R = (st.f_int - st.f_ext).reshape(-1, 3)[nodes]
    dW = MPI.COMM_WORLD.allreduce(float(np.sum(R * ((X - c) @ (Q @ dA).T))), op=MPI.SUM)
    theta, _ = picture_frame_angles(picture_frame_displacement(gamma, L), L)
    return dW / (L * np.sin(theta))


def frame_scene(degree, rotation=None, gamma=GAMMA):
    A = picture_frame_affine(gamma)
    sets = [f"ply.0.size=[{L}, {L}]", "ply.0.mesh.size=2.5" if degree == 1 else "ply.0.mesh.size=5.0",
            f"ply.0.mesh.degree={degree}",
            f"clamp.frame.affine.matrix={A.tolist()}",
            f"clamp.frame.affine.center=[{L / 2}, {L / 2}]",
            "clamp.frame.ramp_time=0.007", "solver.end_time=0.012", "solver.damping=1500.0",
            # tension stiffness lowered 10x to take 3x fewer steps: the answer is kinematic
            "material.G1151.C11=1000.0", "material.G1151.C22=1000.0",
            "solver.progress_interval=0.0", f"probe.centre.point=[{L / 2}, {L / 2}]",
            f"probe.quarter.point=[{L / 4}, {3 * L / 4}]"]
    if rotation is not None:
        sets += [f"clamp.frame.rotation.axis={list(rotation[0])}",
                 f"clamp.frame.rotation.angle={rotation[1]}"]
    return load_scene("demos/picture_frame.toml", sets)


@pytest.mark.parametrize("degree,rotation", [(1, None), (2, None), (1, ((1.0, 2.0, 3.0), 70.0))])
def test_uniform_shear_equals_frame_angle(degree, rotation):
    scene = frame_scene(degree, rotation)
    solver = prepare(scene, log=lambda *a, **k: None)
    solver.run()
    st = solver.plies[0]
    comm = MPI.COMM_WORLD
    worst = comm.allreduce(np.abs(np.degrees(np.abs(st.gamma) - GAMMA)).max(), op=MPI.MAX)
    print(f"worst shear deviation {worst:.4f} deg")
    assert worst < 0.2, f"max |γ − γ_frame| = {worst:.3f}°"
    # the interior follows the homogeneous map x = c + Q A (X − c)
    Q = np.eye(3) if rotation is None else rotation_3d(rotation[0], np.radians(rotation[1]))
    A3 = np.eye(3)
    A3[:2, :2] = picture_frame_affine(GAMMA)
    c = np.array([L / 2, L / 2, 0.0])
    X = st.ply.X.reshape(-1, 3)[:st.ply.n_owned]
    x = st.ply.x.reshape(-1, 3)[:st.ply.n_owned]
    exact = c + (X - c) @ (Q @ A3).T
    dev = comm.allreduce(np.abs(x - exact).max(), op=MPI.MAX)
    assert dev < 2e-3 * L
    # yarns stay inextensible: the frame keeps their lengths, so should the interior
    assert comm.allreduce(np.abs(st.state[:, [0, 4]]).max(), op=MPI.MAX) < 1e-3 * 1000.0
    # the frame force against the energy method's closed form, within 0.1 % (measured: 1e-5
    # unrotated, 2e-4 rotated by 70°, of F = 0.836 N, F_s = 0.471 N): the law integrated in
    # steps over the ramp, against ∫ C12 in closed form
    F = frame_force(solver, GAMMA, Q)
    F_ref, Fs_ref = picture_frame_force(picture_frame_displacement(GAMMA, L), L,
                                        c12_polynomial(scene.materials["G1151"].C12_polynomial))
    print(f"frame force {F:.6g} N, closed form {F_ref:.6g} N ({F / F_ref - 1:.2g}; "
          f"F_s = {Fs_ref:.4g} N)")
    assert F == pytest.approx(F_ref, rel=1e-3)


def test_locking_range_with_a_steep_c12_table():
    """Shear into the locking range: picture frame to 58° with a C12 table that rises from
    0.1 N/mm to 300 N/mm between 45° and 60° (3000x, 30 % of the yarn stiffness used here).
    The run must stay stable on its automatic step (the stable-step estimate takes the largest
    C12 over 0-60°), shear uniformly to the frame angle, and store the shear energy of the
    reference, W = L² ∫₀^γ T(g) dg with T(γ) = cos γ ∫₀^γ C12 (tests/references.py), at the
    end of the hold; the energy balance closes; and the frame force is the closed form
    F = L T(γ)/sin θ within 0.1 % (measured: 830.3 N, 1.5e-7 off)."""
    from references import c12_table, shear_energy

    gamma = np.radians(58.0)
    table = [[0.0, 0.1], [np.radians(45.0), 0.1], [np.radians(52.0), 20.0],
             [np.radians(60.0), 300.0]]
    scene = frame_scene(1, gamma=gamma)
    scene.materials["G1151"].C12_polynomial = None
    scene.materials["G1151"].C12_table = [list(map(float, r)) for r in table]
    solver = prepare(scene, log=lambda *a, **k: None)
    res = solver.run()
    st = solver.plies[0]
    comm = MPI.COMM_WORLD
    worst = comm.allreduce(np.abs(np.degrees(np.abs(st.gamma) - gamma)).max(), op=MPI.MAX)
    W_ref = L * L * shear_energy(gamma, c12_table(table))
    e = res.energies
    print(f"58° steep table: worst |γ − γ_frame| = {worst:.3f}°, stored {e['internal']:.5g} "
          f"vs reference {W_ref:.5g} N·mm, balance error {e['balance_error']:.2e}")
    assert np.isfinite(e["internal"]) and abs(e["balance_error"]) < 1e-9
    assert worst < 0.3
    assert e["internal"] == pytest.approx(W_ref, rel=0.02)
    F = frame_force(solver, gamma)
    F_ref, _ = picture_frame_force(picture_frame_displacement(gamma, L), L, c12_table(table))
    print(f"58° frame force {F:.6g} N, closed form {F_ref:.6g} N ({F / F_ref - 1:.2g})")
    assert F == pytest.approx(F_ref, rel=1e-3)
