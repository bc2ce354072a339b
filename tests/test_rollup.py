"""End-moment roll-up into a full circle (Sze 2004, docs/verification.md): demos/rollup.toml
as it stands, through the solver's own scene objects: the root [[clamp]] (positions and, by its
``slope = "clamped"`` key, the edge normal) and the [[edge_moment]] at the free end X = L, a
follower moment m per unit length ramped to m = 2π D11/L.

A strip L = 100 mm, width 10 mm. The static curvature must be uniform, κ11 = m/D11 = 2π/L, so
M11 = m everywhere, and the tip must come back to the clamp (tests/references.py rollup_tip:
the closed form R(sin(L/R), 1 − cos(L/R)) at m = 2πD/L, a full circle). The second test
rotates the whole setup rigidly by 120° about (1, 2, 3) during the ramp (the root clamp's
``rotation``; the follower moment turns with the edge it acts on): objectivity of the moment
update through 2π + 120°.

Why D12 = 10 (measured, 2026-12-12, h = 5 mm aligned lattice unless stated; y-dev = largest
lateral drift; "the conservative rotating clamp" is a slope-only clamp at the tip whose normal
turned by 2π, positions free, which the scene format does not offer):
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
from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene

COMMON = ["output.frames=0", "solver.progress_interval=0", "material.G1151.D12=10.0",
          "material.G1151.C12=[10.0]"]
ROTATED = ["clamp.clamp.rotation={axis = [1.0, 2.0, 3.0], angle = 120.0}",
           "clamp.clamp.rotation.center=[0.0, 5.0]"]


def roll(*extra):
    """Run demos/rollup.toml; returns (|tip − root| / L, M11 / m per quadrature point, the
    energies). Measured: 0.075 % (0.072 % rotated) of L, M11/m in [0.997, 1.011]."""
    comm = MPI.COMM_WORLD
    scene = load_scene("demos/rollup.toml", COMMON + list(extra))
    (clamp,) = scene.clamps
    (moment,) = scene.edge_moments
    assert clamp.slope == "clamped" and scene.solver.damping > 0.0
    L, W = scene.plies[0].size
    D = scene.materials["G1151"].D11
    m = 2.0 * np.pi * D / L
    assert moment.moment == pytest.approx(m, rel=1e-12)
    solver = prepare(scene, comm, log=lambda *a, **k: None)
    r = solver.run(None)
    x_ref, z_ref = rollup_tip(L, D, m)
    assert abs(x_ref) < 1e-9 * L and abs(z_ref) < 1e-9 * L        # a full circle
    tip_x = np.array(r.probes["tip"]["position"])
    root_x = np.array(r.probes["root"]["position"])
    M11 = np.concatenate(comm.allgather(solver.plies[0].M[:, 0]))
    return np.linalg.norm(tip_x - root_x) / L, M11 / m, solver.energies()


def check_energies(e):
    """The strip at rest as a full circle, κ11 = 2π/L uniform: its internal work is the strain
    energy ½ D11 κ11² L W = 2π² D11 W / L (linear in κ, so the incremental work ∫ M dκ is that),
    and the bending share carries it. The follower moment's work, ∫ m W dφ over the tip's
    rotation φ = 0 … 2π, is that energy and what the damping took: external work."""
    L, W, D = 100.0, 10.0, 10.5
    U = 2.0 * np.pi ** 2 * D * W / L
    assert abs(e["internal"] - U) < 5e-3 * U
    assert abs(e["bending"] - U) < 1e-2 * U
    assert e["kinetic"] < 1e-6 * U
    assert e["damping"] > 0.0
    assert abs(e["external"] - e["damping"] - U) < 5e-3 * U


def test_full_circle():
    gap, M, e = roll()
    assert gap < 1e-3
    assert abs(M.mean() - 1.0) < 5e-3 and M.min() > 0.98 and M.max() < 1.02
    check_energies(e)


def test_full_circle_rotated():
    gap, M, e = roll(*ROTATED)
    assert gap < 1e-3
    assert abs(M.mean() - 1.0) < 5e-3 and M.min() > 0.98 and M.max() < 1.02
    check_energies(e)
