"""Clamps whose node sets overlap (docs/scene-format.md, ``[[clamp]]``): an entry (a component
of a node) two clamps hold has one prescribed motion and one reaction, reported by the first of
them in the scene file; two clamps prescribing different motions to a shared entry are refused.

The physics check is a sheet hanging under gravity: a membrane ply, L × W = 40 × 40 mm, its
edges X = 0 ("left") and X = L ("right") and Y = 0 ("bottom") held fixed in all components,
its edge Y = W ("top") held in z only. The bottom edge shares its corners with the left and the
right edge (all three components), the top edge shares the z of its corners with them. Damped
to rest, the whole sheet is in equilibrium: the internal forces of the terms sum to zero
(translation invariance), so the clamps' reactions balance the dead load,

    Σ_clamps R = −Σ f_ext = −ρ L W g,   i.e.   Σ R_z = ρ L W |g|,  Σ R_x = Σ R_y = 0,

with every clamped entry counted once (counted by each clamp holding it, the sum would exceed
the weight by the corners' share: 4 % on this lattice). The clamps are fixed, so they do no
work: the external work is the gravity's, Σ m g·(x − X).
"""

import json
import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

from fenicsx_drape.run import prepare
from fenicsx_drape.scene import SceneError, load_scene
from mpi_launch import mpi_launcher
from scene_runs import run

L = W = 40.0
RHO, G = 6.3e-10, 9810.0          # t/mm², mm/s²
WEIGHT = RHO * L * W * G          # N
EDGES = {"left": "{ xmax = 0.01 }", "right": f"{{ xmin = {L - 0.01} }}",
         "bottom": "{ ymax = 0.01 }", "top": f"{{ ymin = {W - 0.01} }}"}
#: the hanging sheet (module docstring); 27 thousand explicit steps, at rest to 1e-9 of its weight
HEADER = f"""
[material.fabric]
areal_density = {RHO}
thickness = 1.3
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[[ply]]
name = "sheet"
material = "fabric"
size = [{L}, {W}]
mesh = {{ kind = "aligned", size = 8.0, degree = 1 }}

[gravity]
acceleration = [0.0, 0.0, {-G}]

[solver]
end_time = 0.04
damping = 1000.0
progress_interval = 0.0

[output]
frames = 0
"""


def clamp(name, box, components=None):
    text = f'\n[[clamp]]\nname = "{name}"\nbox = {box}\n'
    if components is not None:
        text += f"components = {json.dumps(components)}\n"
    return text


def sheet(tmp_path, order=("left", "right", "bottom", "top"), boxes=None, name="sheet.toml"):
    """The scene file of the hanging sheet with its clamps in ``order`` (``boxes``: other node
    sets by clamp name)."""
    boxes = {**EDGES, **(boxes or {})}
    text = HEADER + "".join(clamp(c, boxes[c], ["z"] if c == "top" else None) for c in order)
    path = tmp_path / name
    path.write_text(text)
    return path


def total(reactions):
    return np.sum([r for r in reactions.values()], axis=0)


def gravity_work(solver):
    """Σ m g·(x − X) over the owned entries, m the physical lumped mass (collective)."""
    st = solver.plies[0]
    n = st.n3
    m = st.ply.mass[:n] / st.ply.mass_scaling
    dz = (st.ply.x[:n] - st.ply.X[:n]).reshape(-1, 3)[:, 2]
    return MPI.COMM_WORLD.allreduce(float(np.dot(m.reshape(-1, 3)[:, 2], -G * dz)), op=MPI.SUM)


def test_overlapping_clamps_carry_the_weight_once(tmp_path):
    """Σ R = (0, 0, ρ L W |g|) to 1e-6 of the weight with the corners shared by two clamps; the
    same sheet with the bottom and top edges stopping short of the corners (nothing shared) moves
    bit for bit the same and reports the same reactions (the corners by the left and right
    clamps, the first in the file); listed in the reverse order, the corners go to the bottom
    and top clamps and the sum is the weight again. The energy balance closes with the
    gravity's work as the external work."""
    solver, r = run(sheet(tmp_path))
    R = total(r.reactions)
    assert abs(R[2] - WEIGHT) < 1e-6 * WEIGHT, (R[2], WEIGHT)
    assert np.abs(R[:2]).max() < 1e-6 * WEIGHT
    assert r.reactions["top"][:2] == [0.0, 0.0]              # its free components
    e = solver.energies()
    assert e["kinetic"] < 1e-12 * e["external"]
    assert abs(e["balance_error"]) < 1e-9
    assert abs(e["external"] - gravity_work(solver)) < 1e-6 * e["external"]

    inner = {"bottom": f"{{ xmin = 0.01, xmax = {L - 0.01}, ymax = 0.01 }}",
             "top": f"{{ xmin = 0.01, xmax = {L - 0.01}, ymin = {W - 0.01} }}"}
    apart, r_apart = run(sheet(tmp_path, boxes=inner, name="apart.toml"))
    assert all(not np.isin(a.nodes, b.nodes).any()
               for i, a in enumerate(apart.clamps) for b in apart.clamps[i + 1:]
               if {a.name, b.name} != {"left", "right"})
    assert np.array_equal(apart.plies[0].ply.x, solver.plies[0].ply.x)
    assert apart.energies() == e
    for name, value in r.reactions.items():
        assert np.allclose(value, r_apart.reactions[name], rtol=1e-12, atol=1e-15 * WEIGHT)

    reverse, r_rev = run(sheet(tmp_path, order=("top", "bottom", "right", "left"),
                               name="reverse.toml"))
    assert abs(total(r_rev.reactions)[2] - WEIGHT) < 1e-6 * WEIGHT
    corners = r.reactions["left"][2] - r_rev.reactions["left"][2]
    assert corners > 1e-3 * WEIGHT                           # the corners' share moved...
    assert abs(r_rev.reactions["bottom"][2] + r_rev.reactions["top"][2]
               - r.reactions["bottom"][2] - r.reactions["top"][2]
               - corners - (r.reactions["right"][2] - r_rev.reactions["right"][2])) \
        < 1e-9 * WEIGHT                                      # ...to the bottom and top


# --- conflicting motions ------------------------------------------------------------------------

@pytest.mark.parametrize("overrides,pairs", [
    (["clamp.right.displacement=[1.0, 0.0, 0.0]"], [("right", "bottom")]),
    (["clamp.right.displacement=[0.0, 0.0, 1.0]"], [("right", "bottom"), ("right", "top")]),
    (["clamp.left.affine={matrix = [[1.1, 0.0], [0.0, 1.0]], center = [20.0, 20.0]}"],
     [("left", "bottom")]),
], ids=["moving-corner", "lifted-edge", "stretched-edge"])
def test_different_motions_of_a_shared_entry_are_refused(tmp_path, overrides, pairs):
    """A corner two clamps hold, one of them moving it: the scene is refused when it is built,
    the message naming both clamps and the ply (and only the pairs that disagree: the top edge
    holds z only, which the sideways moves leave fixed)."""
    with pytest.raises(SceneError) as exc:
        prepare(load_scene(sheet(tmp_path), overrides), MPI.COMM_WORLD, log=lambda *a, **k: None)
    msg = str(exc.value)
    for a, b in pairs:
        assert f"[clamp '{a}'] and [clamp '{b}'] prescribe different motions" in msg, msg
    assert msg.count("prescribe different motions") == len(pairs), msg
    assert "ply 'sheet'" in msg


def test_the_same_motion_of_a_shared_entry_is_allowed(tmp_path):
    """Shared entries prescribed the same motion are no conflict: a moving clamp and a corner
    clamp with the same displacement and ramp, a sideways move of the right edge against the
    top edge's z hold (the bottom stopping short of the corner), fixed holds with different
    ramps. The same end position by a different ramp is a different motion."""
    corner = "{ xmin = 39.99, ymax = 0.01 }"
    moved = ["clamp.right.displacement=[1.0, 0.0, 0.0]", "clamp.right.ramp_time=0.01"]
    path = sheet(tmp_path, order=("left", "right", "corner", "top"), boxes={"corner": corner})
    same = moved + ["clamp.corner.displacement=[1.0, 0.0, 0.0]", "clamp.corner.ramp_time=0.01",
                    "clamp.left.ramp_time=0.02", "solver.end_time=0.001"]
    solver = prepare(load_scene(path, same), MPI.COMM_WORLD, log=lambda *a, **k: None)
    assert [c.name for c in solver.clamps] == ["left", "right", "corner", "top"]
    with pytest.raises(SceneError, match="'right'] and \\[clamp 'corner'] prescribe"):
        prepare(load_scene(path, same + ["clamp.corner.ramp_time=0.02"]), MPI.COMM_WORLD,
                log=lambda *a, **k: None)
    short = sheet(tmp_path, boxes={"bottom": f"{{ xmax = {L - 0.01}, ymax = 0.01 }}"},
                  name="short.toml")
    prepare(load_scene(short, moved), MPI.COMM_WORLD, log=lambda *a, **k: None)


# --- MPI ----------------------------------------------------------------------------------------

def mpirun(n, scene, out, check=True):
    exe, env = mpi_launcher()
    cmd = [exe, "-n", str(n), sys.executable, "-m", "fenicsx_drape.cli", "run", str(scene),
           "--output", str(out), "--quiet"]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    if not check:
        return p
    assert p.returncode == 0, p.stdout + p.stderr
    with open(out / "results.json") as fh:
        return json.load(fh)


@pytest.mark.mpi
def test_overlapping_clamps_on_one_and_two_ranks_agree(tmp_path):
    """The hanging sheet on 2 ranks: each clamp's reaction as on 1 rank to 1e-6 of the largest
    (as tests/test_mpi.py; measured 5e-10), the sum the weight on both; the conflicting scene
    is refused on 2 ranks as on 1."""
    path = sheet(tmp_path)
    r1, r2 = mpirun(1, path, tmp_path / "np1"), mpirun(2, path, tmp_path / "np2")
    assert r1["ranks"] == 1 and r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    for r in (r1, r2):
        assert abs(total(r["reactions"])[2] - WEIGHT) < 1e-6 * WEIGHT
        assert abs(r["energies"]["balance_error"]) < 1e-9
    F = np.abs(list(r1["reactions"].values())).max()       # the edges' pull, 0.93 N
    for name in EDGES:
        err = np.abs(np.array(r1["reactions"][name]) - r2["reactions"][name]).max()
        assert err <= 1e-6 * F, (name, err)
    bad = tmp_path / "bad.toml"
    moved = 'box = { ymax = 0.01 }\ndisplacement = [0.0, 1.0, 0.0]'
    bad.write_text(path.read_text().replace('box = { ymax = 0.01 }', moved))
    p = mpirun(2, bad, tmp_path / "bad", check=False)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "[clamp 'left'] and [clamp 'bottom'] prescribe different motions" in p.stderr
    assert "[clamp 'right'] and [clamp 'bottom'] prescribe different motions" in p.stderr


def test_implicit_tension_carries_the_weight_to_its_tolerance(tmp_path):
    """The same sheet with the yarn tension implicit (docs/implicit-tension.md): at rest the
    reactions balance the weight to the solve's stopping tolerance, not to round-off (the
    multipliers stop within the strain tolerance τ, a force of order C11 τ per yarn: at the
    default τ = 1e-7 the sum is 3e-5 of this light sheet's weight off); at τ = 1e-10 it is
    within 1e-8 of it in z and the balance closes to 1e-7."""
    solver, r = run(sheet(tmp_path), ['solver.yarn_tension="implicit"',
                                      "solver.yarn_tension_tolerance=1e-10"])
    R = total(r.reactions)
    assert abs(R[2] - WEIGHT) < 1e-8 * WEIGHT, (R[2], WEIGHT)
    # in the plane the yarns' own residual forces (C11 τ per yarn ≈ 8e-4 of the weight at
    # most) are what is left
    assert np.abs(R[:2]).max() < 1e-5 * WEIGHT
    assert abs(solver.energies()["balance_error"]) < 1e-7
