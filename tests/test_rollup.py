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

P1 (the rotation-free yarn hinges of physics/yarn_bending.py, docs/method.md §4c), at
C11 = C22 = 10⁴ N/mm with no tension scaling and G1151's own D12 = 0 and C12: the same strip on the
aligned lattice (``mesh.degree = 1``, "centre" diagonals), the tension implicit
(``solver.yarn_tension = "implicit"``, which lifts the tension's step bound: 7.7 thousand steps
at h = 5 mm instead of 542 thousand). P1 has no twist term, so the lateral–torsional mode above
is the model's, and it is measured there too (2026-12-24, h = 5 mm; the explicit and the
implicit tension alike): the lateral drift stays below 1e-7 mm up to t ≈ 0.19 s and then grows
≈ 250-fold per 0.01 s (3e-7 mm at 332° of roll, 1e-4 at 342°, 0.1 mm at 346°, M11 ≈ 0.97 m:
0.92–0.96 of a turn), in waves of 30–40 mm along the strip with the weft chord tilting out of
the ply (a twist), then the run breaks up (M11/m between −7 and 10, 0.23 s). At h = 2.5 mm it
breaks up at 0.19–0.20 s. A strip one cell wide (W = 5 mm at h = 5, or W = 10 at h = 10) drifts
from the start (0.1 mm at t = 0.05 s, 9°) and a stiffer shear makes it worse (C12 = [1]: breaks
up before 0.2 s; C12 = [10]: 4e-3 mm at 200° already), nor does in-plane yarn bending hold it
(material.in_plane_bending = 1 N·mm: the strip reaches 351° and breaks up at 0.3 s, under the
full moment; 100 N·mm: drifts from 200°), so neither a narrow strip nor a stiffer shear or
in-plane bending gives a legitimate closed test. What does: the strip held laterally, y = Y on
every node (:data:`LATERAL`: a second [[clamp]] over the whole ply holding y only, zero
displacement). The closed form is a planar elastica in the x–z plane, y = Y everywhere, so the
restraint does no work in it and the answer stays exact; it takes out the lateral drift of the
mode (the twist it leaves free does not grow: the tip's corners end 0.017 mm apart in z at
h = 5 mm).

The P1 strip then closes to round-off: a chain of equal hinges is a regular polygon (§4c), and
measured the tip is 1.4e-6 / 3.3e-6 / 4.3e-6 L from the root at h = 10 / 5 / 2.5 mm, M11/m in
[0.999, 1.001]. Its energies are those of the discrete ring: the interior hinges stand for
(L − h) W of the strip, the clamp hinge for the half segment at the clamp (the support's
energy, "slope_clamps"), and the half cell at the free end has no hinge (the moment acts on
that rigid end segment), so the bending energy is U (1 − h/L), the clamp hinges' −U h/(2L), and
the moment's work less the damping is U (1 − h/(2L)), U = 2π² D11 W/L: the continuum's energy
at O(h) (measured 19.690, −0.518 and 20.210 N·mm at h = 5, U = 20.726).
"""

from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from references import rollup_tip
from fenicsx_drape.model.yarn_lines import WARP
from fenicsx_drape.physics.yarn_bending import FAMILY_SIGN
from fenicsx_drape.run import prepare
from fenicsx_drape.scene import load_scene

COMMON = ["output.frames=0", "solver.progress_interval=0", "material.G1151.D12=10.0",
          "material.G1151.C12=[10.0]"]
ROTATED = ["clamp.clamp.rotation={axis = [1.0, 2.0, 3.0], angle = 120.0}",
           "clamp.clamp.rotation.center=[0.0, 5.0]"]
#: P1 at the real yarn stiffness, G1151's D12 = 0 and C12, the tension implicit
P1 = ["output.frames=0", "solver.progress_interval=0", "solver.tension_stiffness_scaling=1.0",
      'solver.yarn_tension = "implicit"']
#: the lateral restraint of the P1 runs (module docstring): y = Y on every node of the strip,
#: x and z free; after the root clamp, whose nodes it holds in y too
LATERAL = """
[[clamp]]
name = "lateral"
ply = "strip"
box = {}
components = ["y"]
"""
#: the only rigid rotations the lateral restraint lets the strip make: about an axis along y
ROTATED_Y = ["clamp.clamp.rotation={axis = [0.0, 1.0, 0.0], angle = 120.0}",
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


def roll_p1(tmp_path, h, *extra):
    """demos/rollup.toml on P1 at lattice size h, held laterally (module docstring, the scene
    written to ``tmp_path`` with :data:`LATERAL`); returns (|tip − root| / L, M / m of the warp
    hinges, M / m of the weft hinges, the energies)."""
    comm = MPI.COMM_WORLD
    assert comm.size == 1
    path = tmp_path / "rollup_lateral.toml"
    path.write_text(Path("demos/rollup.toml").read_text() + LATERAL)
    mesh = f'ply.0.mesh={{kind = "aligned", size = {h}, degree = 1, diagonals = "centre"}}'
    scene = load_scene(path, P1 + [mesh] + list(extra))
    lateral = scene.clamps[-1]
    assert lateral.components == ("y",) and lateral.displacement == (0.0, 0.0, 0.0)
    material = scene.materials["G1151"]
    assert material.C11 == material.C22 == 1e4 and material.D12 == 0.0
    assert scene.solver.tension_stiffness_scaling == 1.0
    L, W = scene.plies[0].size
    m = 2.0 * np.pi * material.D11 / L
    assert scene.edge_moments[0].moment == pytest.approx(m, rel=1e-12)
    solver = prepare(scene, comm, log=lambda *a, **k: None)
    (state,) = solver.plies
    r = solver.run(None)
    tip_x = np.array(r.probes["tip"]["position"])
    root_x = np.array(r.probes["root"]["position"])
    (bending,) = [t for t in state.terms if t.name == "bending"]
    warp = bending.hinges.sign == FAMILY_SIGN[WARP]
    M = bending.M / m
    return np.linalg.norm(tip_x - root_x) / L, M[warp], M[~warp], solver.energies()


def check_energies_p1(e, h, rotated=False):
    """The P1 ring's energies (module docstring): its interior hinges stand for (L − h) W of
    the strip, the clamp hinges for the half segment at the clamp (the support's), and the half
    cell at the free end has no hinge, so with U = 2π² D11 W/L the bending energy is
    U (1 − h/L), the slope clamps' work −U h/(2L), and the follower moment's work, the external
    work less the clamps', less the damping is the energy of every hinge, U (1 − h/(2L)).
    ``rotated``: the clamp turning under its reaction moment works too, and the damping takes
    the rigid rotation's share, so only the bending energy and the balance (the external work
    less the damping is the internal) are the ring's."""
    L, W, D = 100.0, 10.0, 10.5
    U = 2.0 * np.pi ** 2 * D * W / L
    assert abs(e["bending"] - U * (1.0 - h / L)) < 5e-3 * U
    assert abs(e["internal"] - U * (1.0 - h / L)) < 5e-3 * U
    assert e["kinetic"] < 1e-6 * U
    assert e["damping"] > 0.0
    assert abs(e["external"] - e["damping"] - e["internal"]) < 5e-3 * U
    if not rotated:
        assert abs(e["slope_clamps"] + U * h / (2.0 * L)) < 1e-3 * U
        moment_work = e["external"] - e["slope_clamps"]
        assert abs(moment_work - e["damping"] - U * (1.0 - h / (2.0 * L))) < 5e-3 * U


def check_p1(gap, M11, M22, e, h, rotated=False):
    """Closed (tip within 1e-3 L of the root), M11 = m at every warp hinge within 2 %, no weft
    moment, the energies (:func:`check_energies_p1`)."""
    assert gap < 1e-3
    assert abs(M11.mean() - 1.0) < 5e-3 and M11.min() > 0.98 and M11.max() < 1.02
    assert np.all(np.abs(M22) < 0.02)        # no weft curvature (no weft hinge at h = W)
    check_energies_p1(e, h, rotated)


@pytest.mark.parametrize("h", [10.0, 5.0])
def test_full_circle_p1(tmp_path, h):
    check_p1(*roll_p1(tmp_path, h), h)


@pytest.mark.slow
def test_full_circle_p1_fine(tmp_path):
    check_p1(*roll_p1(tmp_path, 2.5), 2.5)


@pytest.mark.slow
def test_full_circle_p1_explicit_tension(tmp_path):
    """The same with the tension explicit (542 thousand steps at h = 5 mm): the same ring."""
    check_p1(*roll_p1(tmp_path, 5.0, 'solver.yarn_tension = "explicit"'), 5.0)


def test_full_circle_p1_rotated(tmp_path):
    """The roll-up while the root clamp turns the whole setup rigidly by 120° about an axis
    along y (the only rotations the lateral restraint allows): the tip still closes on the
    clamp, 2π + 120° of rotation of the end segment."""
    check_p1(*roll_p1(tmp_path, 5.0, *ROTATED_Y), 5.0, rotated=True)
