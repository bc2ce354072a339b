"""Rigid tools given as surface mesh files in a scene ([[tool]], tools.meshed.MeshedTool).

A ply on an inclined plane is the closed form of Coulomb friction: the plane (a meshed square,
here horizontal, with gravity tilted by θ) holds the ply while tan θ ≤ μ, and beyond it the ply
slides as a rigid body with a = g (sin θ − μ cos θ), so its centre has moved ½ a T² at T. A
force-controlled closed box pressing the ply on the plane carries its steel weight (its mass
from the mesh's enclosed volume) and, at rest, the plane's reaction is the applied force.
"""

import math

import numpy as np
import pytest

from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import SceneError, load_scene
from fenicsx_drape.tools.motion import STEEL_DENSITY

G = 9810.0                        # mm/s²
H = 1.3                           # mm, ply thickness
PLY_MASS = 6.3e-10 * 40.0 * 40.0  # t, the 40 × 40 mm G1151 ply of the scenes below

MATERIAL = """
[material.G1151]
areal_density = 6.3e-10
thickness = 1.3
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]
"""


def write_surface(path, vertices, triangles):
    """A triangle surface mesh file (gmsh MSH via meshio)."""
    import meshio

    T = np.asarray(triangles)
    tags = np.ones(len(T), dtype=int)
    meshio.write(str(path), meshio.Mesh(np.asarray(vertices, float), [("triangle", T)],
                                        cell_data={"gmsh:physical": [tags],
                                                   "gmsh:geometrical": [tags]}),
                 file_format="gmsh22", binary=False)
    return path


def plate(path, half=100.0, z=0.0):
    """A square at height z, normal +z (counter-clockwise seen from above)."""
    V = [[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]]
    return write_surface(path, V, [[0, 1, 2], [0, 2, 3]])


def box(path, lo, hi):
    """A closed box, every triangle's normal (b − a) × (c − a) outwards."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    V = [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
         [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]
    T = [[0, 2, 1], [0, 3, 2],          # bottom, normal −z
         [4, 5, 6], [4, 6, 7],          # top, +z
         [0, 1, 5], [0, 5, 4],          # y = y0, −y
         [2, 3, 7], [2, 7, 6],          # y = y1, +y
         [1, 2, 6], [1, 6, 5],          # x = x1, +x
         [3, 0, 4], [3, 4, 7]]          # x = x0, −x
    return write_surface(path, V, T)


def write_scene(path, text):
    path.write_text(text)
    return path


def incline_scene(tmp_path, theta_deg, mu, end_time, extra="", gravity=True):
    """A 40 mm ply resting on a meshed plate, gravity tilted by θ (or none)."""
    plate(tmp_path / "plate.msh")
    th = math.radians(theta_deg)
    g = (f"[gravity]\nacceleration = [{G * math.sin(th)}, 0.0, {-G * math.cos(th)}]"
         if gravity else "")
    text = f"""
[scene]
name = "incline"
{MATERIAL}
[[ply]]
name = "ply0"
material = "G1151"
size = [40.0, 40.0]
origin = [-20.0, -20.0]
z = {0.5 * H}
mesh = {{ kind = "aligned", size = 5.0 }}

[[tool]]
name = "plate"
file = "plate.msh"
friction = {mu}

{g}

[solver]
end_time = {end_time}
tension_stiffness_scaling = 0.01
progress_interval = 0.0

[output]
frames = 0

[[probe]]
name = "centre"
ply = "ply0"
point = [0.0, 0.0]
{extra}
"""
    return write_scene(tmp_path / "incline.toml", text)


@pytest.mark.parametrize("theta,mu", [(30.0, 0.2), (30.0, 0.0), (15.0, 0.2)])
def test_ply_slides_down_a_meshed_incline_at_g_sin_minus_mu_cos(tmp_path, theta, mu):
    """tan θ > μ: the centre moves ½ g (sin θ − μ cos θ) T² down the slope (x), stays on the
    plane (z), and the run's energy balance closes with the friction dissipation."""
    T = 0.03
    res = run_scene(incline_scene(tmp_path, theta, mu, T), output=tmp_path / "out",
                    log=lambda *a, **k: None)
    th = math.radians(theta)
    a = G * (math.sin(th) - mu * math.cos(th))
    d = res["probes"]["centre"]["displacement"]
    assert d[0] == pytest.approx(0.5 * a * T ** 2, rel=2e-3)
    assert abs(d[1]) < 1e-6 * d[0]
    assert abs(d[2]) < 0.05 * H                       # on the plane: penetration < 5 % of h
    e = res["energies"]
    assert abs(e["balance_error"]) < 1e-2
    # friction dissipation = μ N × distance slid, N = m g cos θ (the ply's weight on the plane)
    assert e["friction"] == pytest.approx(mu * PLY_MASS * G * math.cos(th) * d[0], rel=1e-2, abs=1e-12)
    print(f"theta {theta}, mu {mu}: slid {d[0]:.5f} mm (1/2 a T^2 = {0.5 * a * T ** 2:.5f}), "
          f"balance {e['balance_error']:.2e}")


def test_ply_sticks_on_a_meshed_incline_below_the_friction_angle(tmp_path):
    """tan θ = 0.14 < μ = 0.2: held by friction, the ply moves only by the stick springs'
    elastic stretch, not the ½ g sin θ T² it would slide without friction."""
    T, theta = 0.03, 8.0
    res = run_scene(incline_scene(tmp_path, theta, 0.2, T), output=tmp_path / "out",
                    log=lambda *a, **k: None)
    free = 0.5 * G * math.sin(math.radians(theta)) * T ** 2
    d = res["probes"]["centre"]["displacement"]
    assert abs(d[0]) < 1e-4 * free
    assert res["energies"]["friction"] < 1e-6 * (PLY_MASS * G * free)


def test_force_controlled_box_weighs_its_steel_volume_and_presses_with_its_force(tmp_path):
    """A closed 30×30×10 mm box tool, motion = "force" (mass from its enclosed volume in
    steel) lowered on the ply resting on the plane, no gravity: at rest the plane carries the
    applied force through the ply."""
    F = 5.0
    plate(tmp_path / "plate.msh")
    box(tmp_path / "box.msh", (-15.0, -15.0, H), (15.0, 15.0, H + 10.0))
    extra = f"""
[[tool]]
name = "weight"
file = "box.msh"
motion = "force"
force = {F}
ramp_time = 0.01

[contact]
damping_ratio = 0.5
"""
    path = incline_scene(tmp_path, 0.0, 0.2, 0.03, extra, gravity=False)
    assert "[gravity]" not in path.read_text()
    res = run_scene(path, output=tmp_path / "out", log=lambda *a, **k: None)
    tools = res["contact"]["tools"]
    assert tools["weight"]["mass"] == pytest.approx(STEEL_DENSITY * 30 * 30 * 10, rel=1e-12)
    fz_plate = np.array(res["tool_forces"]["plate"]["force"]).reshape(-1, 3)[:, 2]
    fz_box = np.array(res["tool_forces"]["weight"]["force"]).reshape(-1, 3)[:, 2]
    # the forces on the tools: the ply holds the box up against F and pushes the plane down
    # by F (equilibrium, the box's oscillation on the contact springs damped out by the end)
    assert fz_box[-1] == pytest.approx(F, rel=2e-2)
    assert fz_plate[-1] == pytest.approx(-F, rel=2e-2)


def test_tool_file_errors_name_the_tool(tmp_path):
    base = incline_scene(tmp_path, 0.0, 0.2, 0.01).read_text()
    # missing file
    p = tmp_path / "missing.toml"
    p.write_text(base.replace('file = "plate.msh"', 'file = "nothere.msh"'))
    with pytest.raises(SceneError, match=r"\[tool 'plate'\] file: tool mesh file not found"):
        load_scene(p)
    # a key of another motion
    p.write_text(base.replace('friction = 0.2', 'friction = 0.2\nforce = 3.0'))
    with pytest.raises(SceneError, match=r"\[tool 'plate'\] force: only for motion = \"force\""):
        load_scene(p)
    # inverted normals (plate seen from below): the ply starts behind it, inside the tool
    write_surface(tmp_path / "plate.msh", [[-100, -100, 0], [100, -100, 0], [100, 100, 0],
                                           [-100, 100, 0]], [[0, 2, 1], [0, 3, 2]])
    with pytest.raises(SceneError, match=r"\[tool 'plate'\] ply 'ply0' starts inside the tool"):
        run_scene(write_scene(tmp_path / "keep.toml", base), output=tmp_path / "o1",
                  log=lambda *a, **k: None)
    assert not (tmp_path / "o1" / "results.json").exists()
    # a closed box with inward normals
    box(tmp_path / "inv.msh", (-15.0, -15.0, 5.0), (15.0, 15.0, 10.0))
    import meshio
    m = meshio.read(tmp_path / "inv.msh")
    write_surface(tmp_path / "inv.msh", m.points, m.cells_dict["triangle"][:, [0, 2, 1]])
    p.write_text(base + '\n[[tool]]\nname = "lid"\nfile = "inv.msh"\n')
    with pytest.raises(SceneError, match=r"\[tool 'lid'\] file: .*point into the tool material"):
        run_scene(p, output=tmp_path / "o2", log=lambda *a, **k: None)
    # an open surface under force control has no volume for its mass
    plate(tmp_path / "lid.msh", half=10.0, z=5.0)
    p.write_text(base + '\n[[tool]]\nname = "lid"\nfile = "lid.msh"\nflip = true\n'
                        'motion = "force"\nforce = 1.0\n')
    with pytest.raises(SceneError, match=r"\[tool 'lid'\] mass: .*open surface"):
        run_scene(p, output=tmp_path / "o3", log=lambda *a, **k: None)




@pytest.mark.mpi
def test_meshed_incline_one_and_two_ranks_agree(tmp_path):
    """The sliding ply of a [[tool]] scene through the command line on 1 and 2 ranks."""
    from test_mpi import mpirun

    scene = incline_scene(tmp_path, 30.0, 0.2, 0.01)
    r1 = mpirun(1, str(scene), tmp_path / "np1", [])
    r2 = mpirun(2, str(scene), tmp_path / "np2", [])
    assert r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    d1 = np.array(r1["probes"]["centre"]["displacement"])
    d2 = np.array(r2["probes"]["centre"]["displacement"])
    assert np.abs(d1 - d2).max() < 1e-8 * np.abs(d1).max()
    f1 = np.array(r1["tool_forces"]["plate"]["force"])
    f2 = np.array(r2["tool_forces"]["plate"]["force"])
    assert np.abs(f1 - f2).max() < 1e-8 * np.abs(f1).max()
    assert r2["energies"]["friction"] == pytest.approx(r1["energies"]["friction"], rel=1e-8)


def test_tool_verlet_lists_give_the_full_search_result(tmp_path, monkeypatch):
    """The step loop gives a meshed tool's nodes Verlet lists of triangles
    (MeshedTool.neighbours, rebuilt beyond the skin); a short meshed-tooling forming run is the
    same as with the full tree search for every node and step (monkeypatched away)."""
    from fenicsx_drape.tools.meshed import MeshedTool

    args = ["--set", "ply.0.mesh.size=30.0", "--set", "solver.end_time=0.01",
            "--set", "tooling.punch_stroke=5.0", "--set", 'tooling.representation="mesh"',
            "--set", "tooling.mesh_size=8.0", "--set", "output.frames=0",
            "--set", "tooling.punch_gap=0.0"]   # from rest on the ply: no impact (test_health.py)
    scene = load_scene("demos/hemisphere_1ply.toml", [a for a in args if a != "--set"])
    fast = run_scene(scene, output=tmp_path / "lists", log=lambda *a, **k: None)
    monkeypatch.delattr(MeshedTool, "neighbours")
    scene = load_scene("demos/hemisphere_1ply.toml", [a for a in args if a != "--set"])
    full = run_scene(scene, output=tmp_path / "full", log=lambda *a, **k: None)
    assert fast["contact"]["max_active_tool_nodes"] > 0
    assert fast["steps"] == full["steps"]
    for name in full["probes"]:
        a = np.array(fast["probes"][name]["position"])
        b = np.array(full["probes"][name]["position"])
        assert np.abs(a - b).max() < 1e-9 * np.abs(b).max()
    for tool in ("punch", "die", "holder"):
        a = np.array(fast["tool_forces"][tool]["force"])
        b = np.array(full["tool_forces"][tool]["force"])
        assert np.abs(a - b).max() <= 1e-9 * max(np.abs(b).max(), 1e-12)
