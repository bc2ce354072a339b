"""Kinematic tool–ply contact (``[contact] method = "kinematic"``, physics/contact/kinematic.py):
the contact as a projection of the step's end with a Coulomb impulse, against closed forms at
the large step of the implicit yarn tension, where a penalty k = α m/Δt² has gone soft.

A ply on a plane with gravity tilted by θ is an incline: for tan θ > μ it slides as a rigid
body with a = g (sin θ − μ cos θ), its centre ½ a T² down the slope at T, and friction
dissipates μ N × the distance slid (N = m g cos θ); for tan θ < μ it does not move at all. A ply
dropped from a height lands without penetrating and the inelastic normal impulse dissipates the
fall's m g h; a ply carried by a plate it sticks to gets the plate's work as its kinetic energy.
"""

import math

import numpy as np
import pytest

from fenicsx_drape.errors import SolverError
from fenicsx_drape.run import prepare, run_scene
from fenicsx_drape.scene import ContactSpec, SceneError, load_scene
from test_mesh_tools import MATERIAL, plate, write_scene

G = 9810.0                        # mm/s²
H = 1.3                           # mm, ply thickness
PLY_MASS = 6.3e-10 * 40.0 * 40.0  # t, the 40 × 40 mm G1151 ply of the scenes below
QUIET = {"log": lambda *a, **k: None}
#: the real yarn tension (no stiffness scaling) resolved implicitly: the step is the shear's
LARGE_STEP = ["solver.tension_stiffness_scaling=1.0", 'solver.yarn_tension="implicit"']


def scene(tmp_path, theta_deg=0.0, mu=0.2, end_time=0.03, z=0.5 * H, method="kinematic",
          plate_motion="", extra="", name="kinematic"):
    """A 40 mm ply over a meshed plate (z = 0, normal +z), gravity tilted by θ about y."""
    plate(tmp_path / "plate.msh")
    th = math.radians(theta_deg)
    text = f"""
[scene]
name = "{name}"
{MATERIAL}
[[ply]]
name = "ply0"
material = "G1151"
size = [40.0, 40.0]
origin = [-20.0, -20.0]
z = {z}
mesh = {{ kind = "aligned", size = 5.0 }}

[[tool]]
name = "plate"
file = "plate.msh"
friction = {mu}
{plate_motion}

[contact]
method = "{method}"

[gravity]
acceleration = [{G * math.sin(th)}, 0.0, {-G * math.cos(th)}]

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
    return write_scene(tmp_path / f"{name}.toml", text)


def penalty_time_step(path) -> float:
    """The step the penalty scheme (explicit tension) takes in the scene at ``path`` at full
    tension stiffness."""
    solver = prepare(load_scene(path, ["solver.tension_stiffness_scaling=1.0",
                                       'contact.method="penalty"']), **QUIET)
    return solver.dt


@pytest.mark.parametrize("theta,mu", [(30.0, 0.2), (30.0, 0.0)])
def test_slides_at_g_sin_minus_mu_cos_at_the_large_step(tmp_path, theta, mu):
    """tan θ > μ at a step ≥ 20× the penalty scheme's: ½ g (sin θ − μ cos θ) T² down the slope,
    no penetration, friction dissipation μ N × slip, the balance closed."""
    T = 0.03
    path = scene(tmp_path, theta, mu, T)
    res = run_scene(path, LARGE_STEP, output=tmp_path / "out", **QUIET)
    assert res["time_step"] >= 20.0 * penalty_time_step(path)
    th = math.radians(theta)
    a = G * (math.sin(th) - mu * math.cos(th))
    d = res["probes"]["centre"]["displacement"]
    assert d[0] == pytest.approx(0.5 * a * T ** 2, rel=1e-2)
    assert abs(d[1]) < 1e-9 * d[0]
    assert abs(d[2]) < 1e-9                          # on the plane
    c = res["contact"]
    assert c["method"] == "kinematic"
    assert c["max_penetration"] <= 0.01 * H
    e = res["energies"]
    assert abs(e["balance_error"]) < 1e-4
    # friction dissipation = μ N × the distance slid, N = m g cos θ
    N = PLY_MASS * G * math.cos(th)
    assert e["friction"] == pytest.approx(mu * N * d[0], rel=1e-2, abs=1e-15)
    assert e["contact_energy"] == 0.0                # nothing stored: no springs


def test_sticks_below_the_friction_angle(tmp_path):
    """tan θ = 0.14 < μ = 0.2: the ply does not move (no stick spring to stretch)."""
    res = run_scene(scene(tmp_path, 8.0, 0.2), LARGE_STEP, output=tmp_path / "out", **QUIET)
    d = np.array(res["probes"]["centre"]["displacement"])
    assert np.abs(d).max() < 1e-9
    assert abs(res["energies"]["friction"]) < 1e-15


def test_dropped_ply_lands_without_penetrating(tmp_path):
    """Dropped from 2 mm above the plate (no tilt): it lands at the large step with no
    penetration beyond 1 % of the thickness, rests there, and the inelastic impulse dissipated
    the fall's m g h (K = 0 at rest, no strain)."""
    drop = 2.0
    res = run_scene(scene(tmp_path, z=0.5 * H + drop), LARGE_STEP, output=tmp_path / "out",
                    **QUIET)
    d = res["probes"]["centre"]["displacement"]
    assert d[2] == pytest.approx(-drop, abs=0.01 * H)
    assert d[2] >= -drop - 0.01 * H
    assert res["contact"]["max_penetration"] <= 0.01 * H
    e = res["energies"]
    assert e["kinetic"] < 1e-12 * PLY_MASS * G * drop
    assert e["contact_damping"] == pytest.approx(PLY_MASS * G * drop, rel=1e-3)
    assert abs(e["balance_error"]) < 1e-4


def test_plate_carries_the_ply_it_sticks_to(tmp_path):
    """A plate moved sideways (smooth ramp, peak acceleration 5.8 d/τ² = 5.2 m/s² < μ g with
    μ = 1): the ply sticks, moves with it, and the plate's work is the ply's kinetic energy."""
    T, tau, dist = 0.03, 0.06, 2.0
    motion = (f'motion = "prescribed"\ndisplacement = [{dist}, 0.0, 0.0]\n'
              f'ramp = "smooth"\ntime = {tau}')
    res = run_scene(scene(tmp_path, 0.0, 1.0, T, plate_motion=motion), LARGE_STEP,
                    output=tmp_path / "out", **QUIET)
    s = T / tau
    u = dist * s ** 3 * (10 - 15 * s + 6 * s * s)     # the plate's displacement at T
    d = res["probes"]["centre"]["displacement"]
    assert d[0] == pytest.approx(u, rel=1e-9)
    e = res["energies"]
    assert e["tool"] == pytest.approx(e["kinetic"], rel=1e-3)
    assert abs(e["friction"]) < 1e-6 * e["tool"]
    assert abs(e["balance_error"]) < 1e-4


def test_penalty_is_the_default(tmp_path):
    assert ContactSpec().method == "penalty"
    text = scene(tmp_path).read_text().replace('method = "kinematic"\n', "")
    assert load_scene(write_scene(tmp_path / "default.toml", text)).contact.method == "penalty"


def test_unknown_method_names_the_key_and_the_choices(tmp_path):
    path = scene(tmp_path, method="implicit")
    with pytest.raises(SceneError, match=r"\[contact\] method: must be one of penalty, kinematic"):
        load_scene(path)


def test_ply_ply_contact_is_refused(tmp_path):
    """Kinematic ply–ply contact does not exist: a stack with ply–ply contact on says so
    (ply_contact = false or the penalty) rather than running without it."""
    second = f"""
[[ply]]
name = "ply1"
material = "G1151"
size = [40.0, 40.0]
origin = [-20.0, -20.0]
z = {1.5 * H + 0.1}
mesh = {{ kind = "aligned", size = 5.0 }}
"""
    path = scene(tmp_path, extra=second)
    with pytest.raises(SolverError, match=r"ply_contact = false.*method = \"penalty\""):
        prepare(load_scene(path), **QUIET)
    solver = prepare(load_scene(path, ["contact.ply_contact=false"]), **QUIET)
    assert solver.contact.kinematic and not solver.contact.pairs


@pytest.mark.mpi
def test_one_and_two_ranks_agree(tmp_path):
    """The sliding ply on 1 and 2 ranks (explicit tension: the implicit one is serial)."""
    from test_mpi import mpirun

    path = scene(tmp_path, 30.0, 0.2, 0.01)
    r1 = mpirun(1, str(path), tmp_path / "np1", [])
    r2 = mpirun(2, str(path), tmp_path / "np2", [])
    assert r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    d1 = np.array(r1["probes"]["centre"]["displacement"])
    d2 = np.array(r2["probes"]["centre"]["displacement"])
    assert np.abs(d1 - d2).max() < 1e-8 * np.abs(d1).max()
    f1 = np.array(r1["tool_forces"]["plate"]["force"])
    f2 = np.array(r2["tool_forces"]["plate"]["force"])
    assert np.abs(f1 - f2).max() < 1e-8 * np.abs(f1).max()
    assert r2["energies"]["friction"] == pytest.approx(r1["energies"]["friction"], rel=1e-8)
    assert r2["contact"]["max_penetration"] <= 0.01 * H
