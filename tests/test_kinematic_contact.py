"""Kinematic tool–ply contact (``[contact] method = "kinematic"``, physics/contact/kinematic.py):
the contact as a projection of the step's end with a Coulomb impulse, against closed forms at
the large step of the implicit yarn tension, where a penalty k = α m/Δt² has gone soft.

A ply on a plane with gravity tilted by θ is an incline: for tan θ > μ it slides as a rigid
body with a = g (sin θ − μ cos θ), its centre ½ a T² down the slope at T, and friction
dissipates μ N × the distance slid (N = m g cos θ); for tan θ < μ it does not move at all. A ply
dropped from a height lands without penetrating and the inelastic normal impulse dissipates the
fall's m g h; a ply carried by a plate it sticks to gets the plate's work as its kinetic energy.
Ply on ply: the upper ply of a stack on the incline slides on the lower one at
g (sin θ − μ_ply cos θ) while the lower one, held by the plate's larger friction, stays; a ply
dropped on another lands without interpenetrating it; and every impulse between a node and a
triangle conserves momentum exactly.
"""

import math

import numpy as np
import pytest

from fenicsx_drape.physics.contact.kinematic import kinematic_ply_contact
from fenicsx_drape.physics.contact.law import N_STATS
from fenicsx_drape.physics.contact.ply_contact import ContactPair
from fenicsx_drape.run import prepare, run_scene
from fenicsx_drape.scene import ContactSpec, SceneError, load_scene
from mpi_launch import mpi_launcher
from test_mesh_tools import MATERIAL, box, plate, write_scene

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


def pressed_scene(tmp_path, theta, mu_plate, mu_box, force):
    """The incline with a 30 × 30 mm box (motion = "force", no ramp) resting on the ply from
    the start."""
    box(tmp_path / "box.msh", (-15.0, -15.0, H), (15.0, 15.0, H + 10.0))
    weight = (f'\n[[tool]]\nname = "weight"\nfile = "box.msh"\nmotion = "force"\n'
              f'force = {force}\nfriction = {mu_box}\n')
    return scene(tmp_path, theta, mu_plate, extra=weight)


@pytest.mark.parametrize("force", [5.0, 1e-3])
def test_force_controlled_box_presses_the_ply_on_the_incline(tmp_path, force):
    """A force-controlled box rests on the ply (it is put on it, its force F a load on the
    nodes under it, carried by the plate): the plate's reaction is F + m g cos θ, the box's F.
    θ = 20°, μ_plate = 0.2 < tan θ, μ_box = 0.3: the friction on the ply, μ_box F +
    μ_plate (F + m g cos θ), holds it under F = 5 N; under F = 1 mN it slides at
    a = g sin θ − (μ_box F + μ_plate (F + m g cos θ))/m."""
    T, theta, mu_p, mu_b = 0.03, 20.0, 0.2, 0.3
    res = run_scene(pressed_scene(tmp_path, theta, mu_p, mu_b, force), LARGE_STEP,
                    output=tmp_path / "out", **QUIET)
    th = math.radians(theta)
    weight = PLY_MASS * G
    f_plate = np.array(res["tool_forces"]["plate"]["force"]).reshape(-1, 3)[-1]
    f_box = np.array(res["tool_forces"]["weight"]["force"]).reshape(-1, 3)[-1]
    # (to the z part of the friction under the box's edges, whose normal is inclined there)
    assert f_box[2] == pytest.approx(force, rel=1e-4)
    assert -f_plate[2] == pytest.approx(force + weight * math.cos(th), rel=1e-4)
    a = G * math.sin(th) - (mu_b * force + mu_p * (force + weight * math.cos(th))) / PLY_MASS
    d = res["probes"]["centre"]["displacement"]
    if a < 0.0:
        assert abs(d[0]) < 1e-9
    else:
        assert d[0] == pytest.approx(0.5 * a * T ** 2, rel=1e-2)
    assert abs(d[2]) < 1e-9
    c = res["contact"]
    assert c["max_penetration"] <= 0.01 * H
    assert abs(res["energies"]["balance_error"]) < 1e-4
    # each tool's friction dissipation, μ N × slip with its own normal force N (sticking: at
    # most that of a µm of slip)
    slip = abs(d[0])
    tools = c["tools"]
    n_box, n_plate = force, force + weight * math.cos(th)
    assert tools["weight"]["final"]["friction"] == pytest.approx(
        mu_b * n_box * slip, rel=2e-2, abs=mu_b * n_box * 1e-6)
    assert tools["plate"]["final"]["friction"] == pytest.approx(
        mu_p * n_plate * slip, rel=2e-2, abs=mu_p * n_plate * 1e-6)
    assert (tools["weight"]["final"]["friction"] + tools["plate"]["final"]["friction"]
            == pytest.approx(c["friction_dissipation_tool"], rel=1e-12, abs=1e-15))


@pytest.mark.parametrize("over", [["solver.yarn_tension_contact_rounds=0"],
                                  ["solver.yarn_tension_contact_rounds=50"],
                                  ["contact.support_fraction=1.0"]],
                         ids=["one-after-the-other", "coupled-rounds", "support-fraction-1"])
def test_force_controlled_box_on_a_stack_presses_down_to_the_plate(tmp_path, over):
    """The box on the upper ply of a stack on the incline: its load reaches the plate through
    the ply pair (the plate carries F + the two plies' weight), and with it the friction of
    every interface: under F = 5 N neither ply moves; with the tension and the contact
    projected one after the other (the default here), solved together in rounds, and with
    every node of the triangle below required for support (``[contact] support_fraction`` 1:
    a flat stack is supported at every node whatever the fraction, Σ w_j = 1)."""
    theta, force = 20.0, 5.0
    box(tmp_path / "box.msh", (-10.0, -10.0, 2.0 * H), (10.0, 10.0, 2.0 * H + 10.0))
    weight = (f'\n[[tool]]\nname = "weight"\nfile = "box.msh"\nmotion = "force"\n'
              f'force = {force}\nfriction = 0.3\n')
    path = scene(tmp_path, theta, 0.2, extra=upper_ply(1.5 * H) + weight)
    res = run_scene(path, LARGE_STEP + over, output=tmp_path / "out", **QUIET)
    th = math.radians(theta)
    weights = (PLY_MASS + 6.3e-10 * 30.0 * 30.0) * G * math.cos(th)
    f_plate = np.array(res["tool_forces"]["plate"]["force"]).reshape(-1, 3)[-1]
    assert -f_plate[2] == pytest.approx(force + weights, rel=1e-4)
    for probe in ("centre", "top"):
        assert np.abs(res["probes"][probe]["displacement"]).max() < 1e-9
    c = res["contact"]
    assert c["max_penetration_ply"] <= 0.01 * H and c["max_penetration_tool"] <= 0.01 * H
    assert abs(res["energies"]["balance_error"]) < 1e-4


def test_ply_pulled_out_from_under_a_force_controlled_box(tmp_path):
    """The upper ply of the stack, pressed onto the lower one by a force-controlled box
    (F = 5 N, μ_box = 0.3), pulled out 2 mm along the warp by a clamp on its front edge
    (smooth ramp), the lower ply held by the plate (μ = 0.8), the real yarn tension implicit,
    the tension and the contact solved together in rounds: the ply slides as a rigid body
    under the box, so the clamp pulls with the sliding friction of both its faces,
    μ_box F + μ_ply (F + m g) (its inertia is nil at the ramp's middle and small elsewhere),
    the ply follows the clamp, each face dissipates μ N × the slide and the yarns store no more
    than their tiny elastic energy. (Projected one after the other, the contact held the ply
    for the first 0.012 s while the tension had pulled it: it ended 0.38 mm behind the clamp,
    its yarns by so much too long, 7.6·10³ N·mm stored against 0.55 of the tension's work.)"""
    F, mu_box, mu_ply, pull, T = 5.0, 0.3, 0.2, 2.0, 0.04
    box(tmp_path / "box.msh", (-10.0, -10.0, 2.0 * H), (10.0, 10.0, 2.0 * H + 10.0))
    extra = f"""
[[tool]]
name = "weight"
file = "box.msh"
motion = "force"
force = {F}
friction = {mu_box}
ramp_time = 0.005

[[clamp]]
name = "pulled"
ply = "ply1"
box = {{ xmin = 14.99, xmax = 16.0 }}
displacement = [{pull}, 0.0, 0.0]
ramp = "smooth"
"""
    path = stack(tmp_path, 0.0, 0.8, mu_ply, 1.5 * H, extra=extra, end_time=T)
    res = run_scene(path, LARGE_STEP + ["solver.yarn_tension_contact_rounds=200"],
                    output=tmp_path / "out", **QUIET)
    w_upper = 6.3e-10 * 30.0 * 30.0 * G
    sliding = mu_box * F + mu_ply * (F + w_upper)
    h = res["history"]
    t = np.array(h["time"])
    fx = np.array(h["reactions"]["pulled"])[:, 0]
    mid = (t > 0.25 * T) & (t < 0.75 * T)
    assert np.abs(fx[mid] / sliding - 1.0).max() < 5e-3
    k = int(np.argmin(np.abs(t - 0.5 * T)))
    assert fx[k] == pytest.approx(sliding, rel=2e-3)
    top = res["probes"]["top"]["displacement"]
    assert top[0] == pytest.approx(pull, rel=2e-3)
    assert abs(res["probes"]["centre"]["displacement"][0]) < 0.02      # the lower ply stays
    c = res["contact"]
    assert c["tools"]["weight"]["final"]["friction"] == pytest.approx(mu_box * F * top[0],
                                                                      rel=2e-2)
    assert c["friction_dissipation"] == pytest.approx(sliding * top[0], rel=2e-2)
    assert c["max_penetration_ply"] <= 0.01 * H and c["max_penetration_tool"] <= 0.01 * H
    e = res["energies"]
    assert e["yarn_tension_energy"] < 1.0              # N·mm (7.6e3 one after the other)
    assert abs(e["balance_error"]) < 1e-6


@pytest.mark.slow
def test_hemisphere_at_the_implicit_tension_step(tmp_path):
    """The one-ply hemisphere (demos/hemisphere_1ply.toml on P1 10 mm, the real yarn tension
    implicit: a step ~180× the explicit tension's) under a force-controlled holder: the pole
    rides on the punch tip, 1 mm above the ply before the 75 mm stroke, so it ends 74 mm down;
    no penetration beyond 1 % of the thickness; the holder rests on the flange with its force;
    the balance closes."""
    res = run_scene("demos/hemisphere_1ply.toml",
                    LARGE_STEP + ["ply.0.mesh.degree=1", "ply.0.mesh.size=10.0",
                                  'contact.method="kinematic"',
                                  "output.frames=0", "solver.progress_interval=0.0",
                                  'tooling.holder={ mode = "force", force = 100.0, mass = 0.02, '
                                  'ramp_time = 0.01 }'],
                    output=tmp_path / "out", **QUIET)
    assert res["time_step"] >= 100.0 * res["time_step_info"]["yarn_tension"]["explicit_critical"]
    assert res["probes"]["pole"]["displacement"][2] == pytest.approx(-74.0, abs=0.01 * H)
    c = res["contact"]
    assert c["max_penetration"] <= 0.01 * H
    assert c["tools"]["holder"]["final"]["force"][2] == pytest.approx(100.0, rel=1e-6)
    assert abs(res["energies"]["balance_error"]) < 1e-4


def test_penalty_is_the_default(tmp_path):
    assert ContactSpec().method == "penalty"
    text = scene(tmp_path).read_text().replace('method = "kinematic"\n', "")
    assert load_scene(write_scene(tmp_path / "default.toml", text)).contact.method == "penalty"


def test_unknown_method_names_the_key_and_the_choices(tmp_path):
    path = scene(tmp_path, method="implicit")
    with pytest.raises(SceneError, match=r"\[contact\] method: must be one of penalty, kinematic"):
        load_scene(path)


def upper_ply(z):
    """A 30 mm ply over the 40 mm one (never beyond its edges) at height z, probed at its
    centre."""
    return f"""
[[ply]]
name = "ply1"
material = "G1151"
size = [30.0, 30.0]
origin = [-15.0, -15.0]
z = {z}
mesh = {{ kind = "aligned", size = 5.0 }}

[[probe]]
name = "top"
ply = "ply1"
point = [0.0, 0.0]
"""


def stack(tmp_path, theta, mu_tool, mu_ply, z_top, extra="", **kw):
    """The 30 mm ply on the 40 mm one (:func:`upper_ply`) with the ply–ply friction μ_ply;
    ``extra`` and ``kw`` (end_time, …) as :func:`scene` takes them."""
    path = scene(tmp_path, theta, mu_tool, extra=upper_ply(z_top) + extra, **kw)
    text = path.read_text().replace('method = "kinematic"',
                                    f'method = "kinematic"\nply_friction = {mu_ply}')
    return write_scene(path, text)


def test_upper_ply_slides_on_the_lower_one(tmp_path):
    """θ = 30°, μ_ply = 0.2, μ_tool = 0.6: the upper ply slides at g (sin θ − μ_ply cos θ); the
    lower one carries the upper one's friction and weight, (sin θ + μ_ply cos θ) ≤ 2 μ_tool cos θ,
    and stays; the ply–ply friction dissipates μ_ply N_top × the distance slid."""
    T, theta, mu_ply = 0.03, 30.0, 0.2
    res = run_scene(stack(tmp_path, theta, 0.6, mu_ply, 1.5 * H), LARGE_STEP,
                    output=tmp_path / "out", **QUIET)
    th = math.radians(theta)
    slid = 0.5 * G * (math.sin(th) - mu_ply * math.cos(th)) * T ** 2
    top = res["probes"]["top"]["displacement"]
    bottom = np.array(res["probes"]["centre"]["displacement"])
    assert top[0] == pytest.approx(slid, rel=1e-2)
    assert abs(top[2]) < 0.01 * H
    assert np.abs(bottom).max() < 1e-6 * slid
    c = res["contact"]
    assert c["ply_pairs"] == [["ply1", "ply0"]]
    assert c["max_penetration_ply"] <= 0.01 * H and c["max_penetration_tool"] <= 0.01 * H
    n_top = 6.3e-10 * 30.0 * 30.0 * G * math.cos(th)
    assert c["friction_dissipation_ply"] == pytest.approx(mu_ply * n_top * top[0], rel=1e-2)
    assert abs(res["energies"]["balance_error"]) < 1e-4


def test_upper_ply_slides_under_a_force_controlled_box(tmp_path):
    """θ = 60°, a force-controlled box (F = 50 mN, about 18 times the upper ply's weight normal
    to the plate; μ_box = 0.01) resting on the upper ply of a stack (μ_ply = 0.05,
    μ_plate = 0.6): the upper ply slides at
    a = g sin θ − (μ_box F + μ_ply (F + m₁ g cos θ))/m₁, the box's load widening the cone of
    both its interfaces; the lower one carries the upper one's friction and its own weight,
    μ_ply (F + m₁ g cos θ) + m₀ g sin θ < μ_plate (F + (m₀ + m₁) g cos θ), and stays: the
    load reaches the plate's cone in every sweep, not only in the first, before the pair had
    dragged the lower ply along (the later sweeps' normal impulses alone, about the upper ply's
    weight, give a cone below the drag: it crept)."""
    T, theta, mu_ply, mu_box, force = 0.03, 60.0, 0.05, 0.01, 0.05
    box(tmp_path / "box.msh", (-10.0, -10.0, 2.0 * H), (10.0, 10.0, 2.0 * H + 10.0))
    weight = (f'\n[[tool]]\nname = "weight"\nfile = "box.msh"\nmotion = "force"\n'
              f'force = {force}\nfriction = {mu_box}\n')
    path = stack(tmp_path, theta, 0.6, mu_ply, 1.5 * H)
    path.write_text(path.read_text() + weight)
    res = run_scene(path, LARGE_STEP, output=tmp_path / "out", **QUIET)
    th = math.radians(theta)
    m1, m0 = 6.3e-10 * 30.0 * 30.0, PLY_MASS
    friction = mu_box * force + mu_ply * (force + m1 * G * math.cos(th))
    a = G * math.sin(th) - friction / m1
    assert mu_ply * (force + m1 * G * math.cos(th)) + m0 * G * math.sin(th) \
        < 0.6 * (force + (m0 + m1) * G * math.cos(th))
    slid = 0.5 * a * T ** 2
    top = res["probes"]["top"]["displacement"]
    bottom = np.array(res["probes"]["centre"]["displacement"])
    assert top[0] == pytest.approx(slid, rel=1e-2)
    assert np.abs(bottom).max() < 1e-4 * slid
    c = res["contact"]
    assert c["max_penetration_ply"] <= 0.01 * H and c["max_penetration_tool"] <= 0.01 * H
    assert abs(res["energies"]["balance_error"]) < 1e-4


def test_ply_dropped_on_another_lands_without_interpenetrating(tmp_path):
    """The upper ply dropped 2 mm onto the lower one lying on the plate: it comes to rest one
    thickness above it, the inelastic impulses dissipated its fall's m g h."""
    drop = 2.0
    res = run_scene(stack(tmp_path, 0.0, 0.2, 0.2, 1.5 * H + drop), LARGE_STEP,
                    output=tmp_path / "out", **QUIET)
    top = res["probes"]["top"]["displacement"]
    bottom = res["probes"]["centre"]["displacement"]
    assert top[2] == pytest.approx(-drop, abs=0.01 * H)
    assert abs(bottom[2]) < 0.01 * H
    c = res["contact"]
    assert c["max_penetration_ply"] <= 0.01 * H and c["max_penetration_tool"] <= 0.01 * H
    e = res["energies"]
    assert e["contact_damping"] == pytest.approx(6.3e-10 * 30.0 * 30.0 * G * drop, rel=1e-2)
    assert abs(e["balance_error"]) < 1e-4


def test_max_sweeps_bounds_each_steps_sweeps(tmp_path):
    """``[contact] max_sweeps``: the upper ply dropped 0.2 mm onto the lower one, with at most
    2 sweeps a step: no step sweeps more (results.json ``projection_sweeps``), some stop there
    (a ply landing on a ply on the plate needs more), and the run reports the bound it ran
    with; 0 and a fraction are refused naming the key."""
    path = stack(tmp_path, 0.0, 0.2, 0.2, 1.5 * H + 0.2, end_time=0.015)
    res = run_scene(path, LARGE_STEP + ["contact.max_sweeps=2"], output=tmp_path / "out",
                    **QUIET)
    sweeps = res["contact"]["projection_sweeps"]
    assert sweeps["max_sweeps"] == 2 and sweeps["max"] <= 2 and sweeps["unconverged"] > 0
    contact = load_scene(path).contact
    assert (contact.max_sweeps, contact.support_fraction) == (60, 0.5)
    for key, bad in (("max_sweeps", "0"), ("max_sweeps", "2.5"), ("support_fraction", "0.0"),
                     ("support_fraction", "1.5")):
        with pytest.raises(SceneError, match=rf"\[contact\] {key}"):
            load_scene(path, [f"contact.{key}={bad}"])


@pytest.mark.parametrize("v_rel", [(0.0, 0.0, -1.0), (30.0, -10.0, -1.0), (0.1, 0.0, -1.0)])
def test_node_triangle_impulse_conserves_momentum(v_rel):
    """A node penetrating a triangle (weights 0.6, 0.25, 0.15, unequal masses) moving into it,
    with slip or stick: after the impulse Σ m v is unchanged to round-off, the gap is closed,
    the relative normal velocity is that of the consistent step, and the forces sum to 0."""
    xb = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    tri = np.array([[0, 1, 2]])
    offset, p, dt = 1.3, 1e-3, 1e-4
    pair = ContactPair(a=1, b=0, slaves=[0], triangles=tri, offset=offset, mu=0.3)
    x_a = np.array([0.5, 0.3, offset - p])
    x_b = xb.ravel().copy()
    v_a = np.array(v_rel, dtype=float)
    v_b = np.zeros(9)
    m_a = np.full(3, 2e-9)
    m_b = np.repeat([3e-9, 1.5e-9, 4e-9], 3)
    momentum = m_a * v_a + np.zeros(3), (m_b * v_b).reshape(3, 3).sum(axis=0)
    p0 = momentum[0] + momentum[1]
    pair.update(x_a, x_b)
    f_a, f_b = np.zeros(3), np.zeros(9)
    parts = np.zeros(3), np.zeros(3), np.zeros(9), np.zeros(9)
    stats = np.zeros(N_STATS)
    no = np.zeros(3, dtype=np.bool_), np.zeros(9, dtype=np.bool_)
    args = (pair.slaves, pair.cand_ptr, pair.cand_tri, pair.cand_d0, 0.0, pair.reach, pair.track,
            pair.triangles, x_a, v_a, x_b, v_b, m_a, m_b, no[0], no[1], np.ones(1), dt, dt, 0.0,
            offset, pair.side, pair.lateral_tol, pair.mu, np.zeros(1), 0.0)
    supported = np.zeros(1, dtype=np.uint8)
    below = np.ones(3, dtype=np.uint8)                # the triangle lies on something
    worst = kinematic_ply_contact(*args, True, f_a, f_b, *parts, np.zeros(1), supported, below,
                                  stats)
    assert worst == pytest.approx(p, rel=1e-9)
    p1 = m_a * v_a + (m_b * v_b).reshape(3, 3).sum(axis=0)
    assert np.abs(p1 - p0).max() <= 1e-14 * np.abs(m_a * (v_a - np.array(v_rel))).max()
    np.testing.assert_allclose(f_a + f_b.reshape(3, 3).sum(axis=0), 0.0,
                               atol=1e-12 * np.abs(f_a).max())
    # the gap closed to second order, O(p²/L), the triangle tilting as its nodes move unequally
    # (the solver sweeps again: physics/contact/kinematic.py)
    after = kinematic_ply_contact(*args, False, f_a, f_b, *parts, np.zeros(1), supported, below,
                                  stats)
    assert after <= 10.0 * p * p / 2.0
    assert stats[0] == 1.0 and supported[0] == 1


@pytest.mark.parametrize("kick", [5.0, 1.5])
def test_node_triangle_cone_bounds_the_steps_whole_impulse(kick):
    """A node penetrating a fixed triangle by p and sliding over it at u₀ = 1 mm/s is stopped
    by a first sweep (P_t = m u₀ < μ P_n = μ m p/Δt = 3 m mm/s: stick); lifted off the
    triangle's offset surface (no penetration: as the tension solved again between two coupled
    rounds leaves it) and pushed along again by ``kick``, a later sweep with the step's cone
    (``accumulate``) bounds the step's whole friction momentum by μ P_n: a kick of 5 mm/s is
    slowed by μ P_n/m − u₀ = 2 mm/s only (it slides, |P_t| = μ P_n), one of 1.5 mm/s is
    stopped (it sticks, |P_t| = m (u₀ + 1.5) < μ P_n). The normal momentum is unchanged."""
    xb = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    tri = np.array([[0, 1, 2]])
    offset, p, dt, mu, u0 = 1.3, 1e-3, 1e-4, 0.3, 1.0
    pair = ContactPair(a=1, b=0, slaves=[0], triangles=tri, offset=offset, mu=mu)
    x_a = np.array([0.5, 0.3, offset - p])
    x_b = xb.ravel().copy()
    v_a = np.array([u0, 0.0, 0.0])
    v_b = np.zeros(9)
    m = 2e-9
    m_a = np.full(3, m)
    m_b = np.full(9, 3e-9)
    pair.update(x_a, x_b)
    f_a, f_b = np.zeros(3), np.zeros(9)
    fric_a, norm_a = np.zeros(3), np.zeros(3)
    parts = fric_a, norm_a, np.zeros(9), np.zeros(9)
    held = np.zeros(3, dtype=np.bool_), np.ones(9, dtype=np.bool_)     # the triangle fixed
    args = (pair.slaves, pair.cand_ptr, pair.cand_tri, pair.cand_d0, 0.0, pair.reach, pair.track,
            pair.triangles, x_a, v_a, x_b, v_b, m_a, m_b, held[0], held[1], np.ones(1), dt, dt,
            0.0, offset, pair.side, pair.lateral_tol, mu, np.zeros(1), 0.0, True, f_a, f_b,
            *parts, np.zeros(1), np.zeros(1, dtype=np.uint8), np.ones(3, dtype=np.uint8),
            np.zeros(N_STATS))
    kinematic_ply_contact(*args, True, True)
    p_n = np.linalg.norm(norm_a) * dt                      # normal momentum (k = 1/Δt)
    assert p_n == pytest.approx(m * p / dt, rel=1e-9)
    assert abs(v_a[0]) < 1e-12 and np.linalg.norm(fric_a) * dt == pytest.approx(m * u0)
    x_a[2] += 2.0 * p                                      # lifted: g = +p, outside the band
    v_a[0] += kick
    kinematic_ply_contact(*args, True, False)
    p_t = np.linalg.norm(fric_a) * dt
    if kick > mu * p_n / m - u0:                           # slides: the whole cone
        assert p_t == pytest.approx(mu * p_n, rel=1e-9)
        assert v_a[0] == pytest.approx(kick - (mu * p_n / m - u0), rel=1e-9)
    else:                                                  # sticks: stopped, within the cone
        assert abs(v_a[0]) < 1e-9
        assert p_t == pytest.approx(m * (u0 + kick), rel=1e-9) and p_t < mu * p_n
    assert np.linalg.norm(norm_a) * dt == pytest.approx(p_n, rel=1e-12)   # no new push
    v_a[0] = kick
    kinematic_ply_contact(*args)                           # a sweep of its own: skipped
    assert v_a[0] == kick


@pytest.mark.mpi
def test_ply_on_ply_one_and_two_ranks_agree(tmp_path):
    """The upper ply dropped 0.2 mm onto the lower one on the 30° incline (it lands, then
    slides on it; the lower one held by the plate): on 2 ranks every rank projects the whole of
    both plies gathered, in the same order as one process, so the positions agree as closely
    as those of the single ply do (the ranks' force sums differ in their last bits) and the
    contact's energies with them."""
    from test_mpi import mpirun_with_log

    path = scene(tmp_path, 30.0, 0.6, end_time=0.01, extra=upper_ply(1.5 * H + 0.2))
    path = write_scene(path, path.read_text().replace(
        'method = "kinematic"', 'method = "kinematic"\nply_friction = 0.2'))
    r1, log1 = mpirun_with_log(1, str(path), tmp_path / "np1", [])
    r2, log2 = mpirun_with_log(2, str(path), tmp_path / "np2", [])
    assert r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    assert r2["contact"]["parallel_ply_contact"] == "allgather"
    # the user is told that the pairs' sweeps do not divide over the processes (once)
    said = "kinematic ply-ply contact on 2 processes: every process sweeps every ply pair (1)"
    assert log2.count(said) == 1 and "kinematic ply-ply contact on" not in log1
    top = np.array(r1["probes"]["top"]["displacement"])
    for probe in ("centre", "top"):         # the tolerance of the single ply's test below
        d1 = np.array(r1["probes"][probe]["displacement"])
        d2 = np.array(r2["probes"][probe]["displacement"])
        assert np.abs(d1 - d2).max() < 1e-8 * np.abs(top).max()
    assert top[0] > 0.01 and top[2] == pytest.approx(-0.2, abs=0.01 * H)   # landed, slid
    for key in ("friction", "contact_damping"):
        assert r1["energies"][key] > 0.0
        assert r2["energies"][key] == pytest.approx(r1["energies"][key], rel=1e-8)
    assert r2["contact"]["max_penetration_ply"] <= 0.01 * H
    assert r2["contact"]["projection_sweeps"] == r1["contact"]["projection_sweeps"]


@pytest.mark.mpi
@pytest.mark.parametrize("pressed", [False, True], ids=["incline", "pressed"])
def test_one_and_two_ranks_agree(tmp_path, pressed):
    """The sliding ply on 1 and 2 ranks, alone or under a force-controlled box (explicit
    tension: the implicit one is serial)."""
    from test_mpi import mpirun

    path = (pressed_scene(tmp_path, 20.0, 0.2, 0.3, 1e-3) if pressed
            else scene(tmp_path, 30.0, 0.2, 0.01))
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


def test_force_controlled_box_dropped_on_the_ply_passes_on_its_momentum(tmp_path):
    """A force-controlled box (F = 1 N, m = 1 kg, no ramp, no gravity on it) let go 0.05 mm
    above a ply lying on the plate falls for t₁ = √(2 d m/F) = 10 ms, lands and rests: its
    momentum is 0 at the start and at the end, so the impulse it gives the ply over the run,
    Σ f_z Δt, is −F T whatever the landing (the landing's impulse m v₁ = F t₁ is the load of
    its step, not dropped: else −F (T − t₁), a third short), and the plate's is
    (F + m_ply g) T, each to a step's F Δt."""
    force, mass, drop = 1.0, 1e-3, 0.05
    box(tmp_path / "box.msh", (-15.0, -15.0, H + drop), (15.0, 15.0, H + drop + 10.0))
    weight = (f'\n[[tool]]\nname = "weight"\nfile = "box.msh"\nmotion = "force"\n'
              f'force = {force}\nmass = {mass}\nfriction = 0.3\n')
    path = scene(tmp_path, 0.0, 0.2, end_time=0.03, extra=weight)
    solver = prepare(load_scene(path, LARGE_STEP), **QUIET)
    contact = next(t for t in solver.terms if t.name == "contact")
    plate_tool, weight_tool = contact.tools
    solver.forces(solver.time)
    impulse_box = impulse_plate = elapsed = 0.0
    steps = 0
    while solver.time < 0.03 - 1e-12:
        solver.advance()
        dt = solver.last_velocity_step
        impulse_box += weight_tool.force_on_plies[2] * dt
        impulse_plate += plate_tool.force_on_plies[2] * dt
        elapsed += dt
        steps += 1
    dt = elapsed / steps
    t_land = math.sqrt(2.0 * drop * mass / force)
    assert elapsed > 2.0 * t_land
    assert weight_tool.velocity[2] == 0.0                     # resting at the end
    assert weight_tool.displacement()[2] == pytest.approx(-drop, abs=1e-6)
    # to a step's F Δt: the box's force is applied from the evaluation at t = 0 on, its load
    # reaches the plate a step after it is placed
    assert impulse_box == pytest.approx(-force * elapsed, abs=1.01 * force * dt)
    assert impulse_plate == pytest.approx((force + PLY_MASS * G) * elapsed,
                                          abs=2.01 * force * dt)
