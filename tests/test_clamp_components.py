"""Clamps holding some components of their nodes only (``[[clamp]] components``,
docs/scene-format.md): the listed components follow the prescribed motion x̂(t), the others
are free.

The physics check is a bias strip on rollers: a membrane ply, yarns at ±45° to x, L × W =
100 × 40 mm, its end X = 0 held in x only and its end X = L held in x and z and pulled by
u = 10 mm along x (λ = 1 + u/L = 1.1), y free at both ends. Nothing then holds the width, and
the strip trellises uniformly (the ideal uniaxial bias test, without the clamped zones of the
bias-extension test): with yarns far stiffer than the shear (C11/C12 ~ 10⁵), a yarn of
direction (cos θ₀, sin θ₀), θ₀ = 45°, keeps its length under x = (λX, λ₂Y), so
λ² cos²θ₀ + λ₂² sin²θ₀ = 1, i.e. λ₂ = √(2 − λ²) = 0.8888: every node at
(λX, Y_c + λ₂(Y − Y_c)), Y_c the centre line (nothing acts along y, so the centre of mass
stays). A homogeneous state is exact for the P1 elements and its traction-free long sides, so
only the yarns' stretch under the shear (relative ~ C12/C11) and what the damping has not yet
settled separate the run from it. The same strip with its ends held in all three components
(the default) is the bias-extension test, not homogeneous: its ends keep their width.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from fenicsx_drape.cli import main
from fenicsx_drape.scene import SceneError, load_scene
from mpi_launch import mpi_launcher
from scene_runs import run

L, W, U = 100.0, 40.0, 10.0
#: the bias strip on rollers (module docstring); P1, the yarn tension implicit (the shear sets
#: the step: 724 steps)
ROLLERS = f"""
[material.fabric]
areal_density = 6.3e-10
thickness = 1.3
C11 = 10000.0
C22 = 10000.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[[ply]]
name = "strip"
material = "fabric"
size = [{L}, {W}]
warp_angle = 45.0
mesh = {{ kind = "aligned", size = 5.0, degree = 1 }}

[[clamp]]
name = "fixed"
box = {{ xmax = 0.01 }}
components = ["x"]

[[clamp]]
name = "pulled"
box = {{ xmin = {L - 0.01} }}
displacement = [{U}, 0.0, 0.0]
components = ["z", "x"]
ramp_time = 0.1

[solver]
end_time = 0.15
damping = 100.0
yarn_tension = "implicit"
progress_interval = 0.0

[output]
frames = 2

[[probe]]
name = "edge"
point = [{L / 2}, {W}]

[[probe]]
name = "corner"
point = [{L}, 0.0]
"""
#: the rollers held in all three components: the bias-extension test
HELD = ["clamp.fixed.components=['x', 'y', 'z']", "clamp.pulled.components=['x', 'y', 'z']"]
TIMING = {"wall_time_s", "solver_wall_time_s", "performance"}


def scene_file(tmp_path, text=ROLLERS, name="rollers.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def owned_positions(solver):
    st = solver.plies[0]
    n = st.ply.n_owned
    return st.ply.X.reshape(-1, 3)[:n], st.ply.x.reshape(-1, 3)[:n]


# --- the scene key -------------------------------------------------------------------------------

MINIMAL = """
[material.m]
areal_density = 6.3e-10
thickness = 1.3
C11 = 1000.0
C22 = 1000.0
C12 = [0.1]

[[ply]]
name = "p"
material = "m"
size = [10.0, 10.0]

[solver]
end_time = 0.01
"""


def clamp_scene(tmp_path, clamp, extra=""):
    return scene_file(tmp_path, MINIMAL + '[[clamp]]\nname = "guide"\nbox = { xmax = 0.01 }\n'
                      + clamp + extra, "clamp.toml")


def test_components_are_read_in_the_order_x_y_z_and_free_the_slope(tmp_path):
    (c,) = load_scene(clamp_scene(tmp_path, 'components = ["z", "x"]')).clamps
    assert c.components == ("x", "z") and c.slope == "free"
    (c,) = load_scene(clamp_scene(tmp_path, "")).clamps
    assert c.components == ("x", "y", "z") and c.slope == "clamped"
    (c,) = load_scene(clamp_scene(tmp_path, 'components = ["y", "x", "z"]')).clamps
    assert c.components == ("x", "y", "z") and c.slope == "clamped"


PLY_CONTACT = """
[[ply]]
name = "q"
material = "m"
size = [10.0, 10.0]
z = 2.0

[contact]
method = "kinematic"
"""


@pytest.mark.parametrize("clamp,key,words,extra", [
    ('components = ["w"]', "components", "unknown component", ""),
    ("components = []", "components", "non-empty", ""),
    ('components = "y"', "components", "list", ""),
    ('components = ["y", "y"]', "components", "twice", ""),
    ('components = ["x"]\nrotation = { axis = [0.0, 0.0, 1.0], angle = 10.0 }', "rotation",
     "cannot rotate", ""),
    ('components = ["x"]\nslope = "clamped"', "slope", "edge tangent", ""),
    ('components = ["x"]\ndisplacement = [1.0, 2.0, 0.0]', "displacement", "nonzero along y", ""),
    ('ply = "p"\ncomponents = ["z"]', "components", "kinematic contact", PLY_CONTACT),
], ids=["unknown", "empty", "not-a-list", "twice", "rotation", "slope", "free-displacement",
        "kinematic-contact"])
def test_bad_components_name_the_clamp_and_the_key(tmp_path, clamp, key, words, extra):
    with pytest.raises(SceneError) as exc:
        load_scene(clamp_scene(tmp_path, clamp, extra))
    msg = str(exc.value)
    assert f"[clamp 'guide'] {key}:" in msg and words in msg, msg


# --- the physics ---------------------------------------------------------------------------------

def test_bias_strip_on_rollers_trellises_uniformly(tmp_path):
    """The closed form of the module docstring: every node at (λX, Y_c + λ₂(Y − Y_c)),
    λ₂ = √(2 − λ²), to 1e-3 mm (of a 4.4 mm contraction of each long side; measured 5e-4);
    the free components carry no reaction, the held ones balance (the strip at rest), the
    energy balance closes with the clamps' work as external work."""
    path = scene_file(tmp_path)
    solver, r = run(path)
    X, x = owned_positions(solver)
    lam = 1.0 + U / L
    lam2 = np.sqrt(2.0 - lam ** 2)
    Yc = 0.5 * W
    assert np.abs(x[:, 0] - lam * X[:, 0]).max() < 1e-3
    assert np.abs(x[:, 1] - (Yc + lam2 * (X[:, 1] - Yc))).max() < 1e-3
    assert np.abs(x[:, 2]).max() == 0.0
    fixed, pulled = np.array(r.reactions["fixed"]), np.array(r.reactions["pulled"])
    assert fixed[1] == fixed[2] == 0.0 and pulled[1] == 0.0     # the free components
    assert pulled[0] > 0.1 and abs(fixed[0] + pulled[0]) < 1e-3 * pulled[0]
    e = solver.energies()
    assert e["kinetic"] < 1e-6 * e["internal"]
    assert abs(e["balance_error"]) < 1e-6
    # the clamps' work is the only external work: the shear energy and what the damping took
    assert abs(e["external"] - e["internal"] - e["damping"]) < 1e-6 * e["external"]

    # held in all three components (the bias-extension test), the ends keep their width
    solver, _ = run(path, HELD)
    X, x = owned_positions(solver)
    ends = (X[:, 0] < 0.01) | (X[:, 0] > L - 0.01)
    assert np.array_equal(x[ends, 1], X[ends, 1])
    assert np.abs(x[:, 1] - (Yc + lam2 * (X[:, 1] - Yc))).max() > 1.0


def test_all_three_components_are_the_default_bit_for_bit(tmp_path):
    """``components = ["x", "y", "z"]`` is the clamp without the key: the same positions,
    velocities, reactions and energies, bit for bit (a short bias extension, P1 and P2)."""
    short = ["solver.end_time=0.002", "clamp.moving.ramp_time=0.1", "ply.0.mesh.size=5.0",
             "output.frames=0", "solver.progress_interval=0"]
    listed = ["clamp.fixed.components=['x', 'y', 'z']", "clamp.moving.components=['z', 'y', 'x']"]
    for mesh in ([], ["ply.0.mesh.degree=2"]):
        a, ra = run("demos/bias_extension.toml", short + mesh)
        b, rb = run("demos/bias_extension.toml", short + mesh + listed)
        assert a.step == b.step > 0
        assert np.array_equal(a.plies[0].ply.x, b.plies[0].ply.x)
        assert np.array_equal(a.plies[0].v, b.plies[0].v)
        assert ra.reactions == rb.reactions and a.energies() == b.energies()
        assert np.abs(ra.reactions["moving"]).max() > 0.0


def mpirun(n, scene, out):
    exe, env = mpi_launcher()
    cmd = [exe, "-n", str(n), sys.executable, "-m", "fenicsx_drape.cli", "run", str(scene),
           "--output", str(out), "--quiet"]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    with open(out / "results.json") as fh:
        return json.load(fh)


@pytest.mark.mpi
def test_rollers_on_one_and_two_ranks_agree(tmp_path):
    """The strip on rollers on 2 ranks (its clamps' nodes and the yarn lines across the
    partition) equals the serial run: probes to 1e-8, reactions to 1e-6 (as tests/test_mpi.py),
    the free components' reactions exactly 0 on both."""
    path = scene_file(tmp_path)
    r1, r2 = mpirun(1, path, tmp_path / "np1"), mpirun(2, path, tmp_path / "np2")
    assert r1["ranks"] == 1 and r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    assert r2["time_step_info"]["yarn_tension"]["strip"]["lines_across_ranks"] > 0
    p1 = np.array([r1["probes"][n]["position"] for n in ("edge", "corner")])
    p2 = np.array([r2["probes"][n]["position"] for n in ("edge", "corner")])
    assert np.abs(p1 - p2).max() <= 1e-8 * np.abs(p1).max()
    lam2 = np.sqrt(2.0 - (1.0 + U / L) ** 2)
    assert abs(p1[0, 1] - 0.5 * W * (1.0 + lam2)) < 1e-3          # the contracted side
    for r in (r1, r2):
        assert r["reactions"]["fixed"][1:] == [0.0, 0.0] and r["reactions"]["pulled"][1] == 0.0
    F = abs(r1["reactions"]["pulled"][0])
    for name in ("fixed", "pulled"):
        err = np.abs(np.array(r1["reactions"][name]) - r2["reactions"][name]).max()
        assert err <= 1e-6 * F, (name, err)
    assert abs(r2["energies"]["balance_error"]) < 1e-6


def test_restart_of_rollers_gives_the_uninterrupted_run(tmp_path):
    """Stopped at step 300 and continued from its checkpoint, the run on rollers ends as the
    uninterrupted one: results.json equal apart from wall times."""
    path = scene_file(tmp_path)
    full, part = tmp_path / "full", tmp_path / "part"
    quiet = ["-q"]
    assert main(["run", str(path), "--output", str(full), *quiet]) == 0
    assert main(["run", str(path), "--output", str(part), "--stop-at", "300", *quiet]) == 4
    assert main(["run", str(path), "--output", str(part), "--restart",
                 str(part / "checkpoint.h5"), *quiet]) == 0

    def results(out):
        with open(out / "results.json") as fh:
            return {k: v for k, v in json.load(fh).items() if k not in TIMING}

    a, b = results(full), results(part)
    assert a == b and a["steps"] > 300
