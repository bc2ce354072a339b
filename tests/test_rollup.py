"""End-moment roll-up into a full circle (Sze 2004, DESIGN §8): demos/rollup.toml.

A strip L = 100 mm, width 10 mm, clamped (position and slope) at X = 0. Its free end X = L is
driven *conservatively*: a slope-only clamp whose prescribed normal n̂(t) turns by 2π·s(t) about
−e_y (the edge axis), positions free (`SlopeClamp`: only the clamped-edge kink terms of
shell.UFLBending act there). The end moment is then the reaction, the static curvature must be
uniform, κ11 = 2π/L, so M11 = D11·2π/L = m everywhere, and the tip must come back to the
clamp (tests/references.py rollup_tip: the closed form R(sin(L/R), 1 − cos(L/R)) at m = 2πD/L).
The second test rotates the whole setup rigidly by 120° about (1, 2, 3) during the ramp (root
clamp rotated, tip normal rotated with it): objectivity of the moment update through 2π + 120°.

Why not the follower edge moment ([[edge_moment]] in demos/rollup.toml) and why D12 = 10
(measured, 2026-12-12, h = 5 mm aligned lattice unless stated; y-dev = largest lateral drift):
- the instability of the previous attempts is not the follower moment: the conservative
  rotating clamp above diverges the same way (t ≈ 0.16 s for D12 = 0 and 0.5, t ≈ 0.19 s for
  D12 = 2, i.e. at ≈ 250°–320° of roll);
- nor the time step (safety 0.45: same divergence time), nor too little damping (300 1/s
  instead of 60: diverges at 0.21 s instead of 0.19 s — a static divergence, negative
  stiffness, not flutter), nor the symmetrising facet term (symmetric=False: same growth), nor
  the facet consistency term (removing it makes it worse), nor the soft membrane (tension
  scaling 0.01 instead of 0.001: same), nor the lattice's one-way diagonals (unstructured
  gmsh mesh: same), nor mesh size (h = 2.5 mm: the same growth rate ≈ 120 1/s);
- the lateral/twist mode grows exponentially once M11 ≳ 0.3 (≈ half of m), at a rate that
  increases with the curvature: a negative geometric stiffness of the bent strip in a
  lateral–torsional mode, resisted only by the twist stiffness D12 (D12 = 0 for G1151); with
  D12 = 10 N·mm the roll-up is stable and closes. (Whether the continuum strip with this law
  really buckles or it is the Kirchhoff–Love curvature n·x,αβ with the incomplete IP terms is
  not settled: mesh-independent, so it is not a mesh artefact.)
- it is not the lateral–torsional buckling of a beam bent about its weak axis either, whose
  critical moment (π/L)√(EI_in-plane · GJ), GJ ∝ D12 W, would vanish with D12 and would match
  the onsets above (≈ 4√D12 N·mm against m W = 6.6 N·mm at tension scaling 0.001: D12 = 2
  unstable late, 10 stable): that moment grows as √C11, yet with the membrane ten times stiffer
  (tension scaling 0.01) D12 = 0.5 diverges at the same t = 0.167 s (2026-12-24; at 0.001 it
  ends with the tip 0.99 L from the root and M11/m between −1.8 and 2.0). The in-plane
  stiffness takes no part: a mode the membrane follows without strain, held by D12 alone.
"""

import numpy as np
import pytest
from mpi4py import MPI

from references import rollup_tip
from fenicsx_drape.model.build import boundary_facets_in, build_clamps, build_plies, build_probes
from fenicsx_drape.scene import load_scene
from fenicsx_drape.physics.loads import Clamp, ramp_value, rotation_matrix
from fenicsx_drape.solver.loop import ExplicitSolver

COMMON = ["output.frames=0", "solver.progress_interval=0", "material.G1151.D12=10.0",
          "material.G1151.C12=[10.0]"]


class SlopeClamp(Clamp):
    """Prescribes only the normal of its edge: n̂(t) = Q_root(s) R(−e_y, turn·s) e_z."""

    turn = 2.0 * np.pi
    root = None

    def normal(self, t):
        s = ramp_value(self.ramp, t, self.ramp_time)
        n = rotation_matrix(np.array([0.0, -1.0, 0.0]), self.turn * s) @ np.array([0.0, 0.0, 1.0])
        if self.root is not None and self.root.rotation_angle:
            n = rotation_matrix(self.root.rotation_axis, s * self.root.rotation_angle) @ n
        return n


def roll(*extra):
    comm = MPI.COMM_WORLD
    scene = load_scene("demos/rollup.toml", COMMON + list(extra))
    plies = build_plies(scene, comm, lambda *a, **k: None)
    (root,) = build_clamps(scene, plies, comm)
    L, W = scene.plies[0].size
    facets = boundary_facets_in(plies[0], {"xmin": L - 0.01, "xmax": L + 1.0,
                                           "ymin": -1.0, "ymax": W + 1.0})
    tip = SlopeClamp(name="tip_slope", ply=0, nodes=np.zeros(0, np.int64),
                     owned=np.zeros(0, bool), X=np.zeros((0, 3)), center=root.center, A=np.eye(3),
                     displacement=np.zeros(3), rotation_axis=np.array([0.0, 0.0, 1.0]),
                     rotation_angle=0.0, ramp=root.ramp, ramp_time=root.ramp_time, facets=facets,
                     slope=True)
    tip.root = root
    solver = ExplicitSolver(comm, plies, [root, tip], scene.gravity, scene.solver,
                            probes=build_probes(scene, plies, comm), n_frames=0,
                            log=lambda *a, **k: None, edge_moments=[])
    r = solver.run(None)
    D = scene.materials["G1151"].D11
    m = 2.0 * np.pi * D / L
    x_ref, z_ref = rollup_tip(L, D, m)
    assert abs(x_ref) < 1e-9 * L and abs(z_ref) < 1e-9 * L        # a full circle
    tip_x = np.array(r.probes["tip"]["position"])
    root_x = np.array(r.probes["root"]["position"])
    M11 = np.concatenate(comm.allgather(solver.plies[0].M[:, 0]))
    return np.linalg.norm(tip_x - root_x) / L, M11 / m, solver.energies()


def check_energies(e):
    """The strip at rest as a full circle, κ11 = 2π/L uniform: its internal work is the strain
    energy ½ D11 κ11² L W = 2π² D11 W / L (linear in κ, so the incremental work ∫ M dκ is that),
    and the bending share carries it. The rotating slope clamp at the tip did most of that work
    and of what the damping took (the root clamp, when it turns, the rest): it is external
    (``slope_clamps``), not internal, as a position clamp's reaction work is (before that, W_int
    read −3 N·mm here: minus the damping)."""
    L, W, D = 100.0, 10.0, 10.5
    U = 2.0 * np.pi ** 2 * D * W / L
    assert abs(e["internal"] - U) < 5e-3 * U
    assert abs(e["bending"] - U) < 1e-2 * U
    assert e["kinetic"] < 1e-6 * U
    assert e["slope_clamps"] > 0.5 * U           # the tip's drive did most of the work


def test_full_circle():
    gap, M, e = roll()
    assert gap < 1e-3
    assert abs(M.mean() - 1.0) < 5e-3 and M.min() > 0.98 and M.max() < 1.02
    check_energies(e)


def test_full_circle_rotated():
    gap, M, e = roll("clamp.clamp.rotation={axis = [1.0, 2.0, 3.0], angle = 120.0}",
                     "clamp.clamp.rotation.center=[0.0, 5.0]")
    assert gap < 1e-3
    assert abs(M.mean() - 1.0) < 5e-3 and M.min() > 0.98 and M.max() < 1.02
    check_energies(e)


def follower_gap(*extra):
    """The follower edge moment m = 2πD11/L of demos/rollup.toml (non-conservative in 3D, but
    with the twist stiffness above it closes as well: measured 0.075 % L unrotated)."""
    from fenicsx_drape.run import run_scene
    scene = load_scene("demos/rollup.toml", COMMON + list(extra))
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        r = run_scene(scene, output=d, log=lambda *a, **k: None)
    tip = np.array(r["probes"]["tip"]["position"])
    root = np.array(r["probes"]["root"]["position"])
    return np.linalg.norm(tip - root) / scene.plies[0].size[0]


@pytest.mark.slow
def test_follower_moment_full_circle():
    assert follower_gap() < 1e-3


@pytest.mark.slow
def test_follower_moment_full_circle_rotated():
    assert follower_gap("clamp.clamp.rotation={axis = [1.0, 2.0, 3.0], angle = 120.0}",
                        "clamp.clamp.rotation.center=[0.0, 5.0]") < 1e-3
