"""The implicit yarn tension and the kinematic contact solved together
(solver/tension_step.py CoupledProjection, docs/implicit-tension.md "With kinematic contact").

Solved one after the other, the contact's projection stretched the yarns after the tension had
been solved, with no tension in that step: the stored yarn energy U_T grew beyond the tension's
work W_T (energy made, which backward Euler in the tension cannot make). Solved together, the
step ends on both constraint sets and W_T − U_T, the scheme's dissipation, is ≥ 0.

A warp strip on a plane, pressed onto it by its weight (a gravity of 10³ g, so that the friction
is felt by the real C11's tension) and pulled along the warp by a clamp at one end, slides as a
rigid body: the clamp's force is the Coulomb friction μ m g of the strip's free nodes (their
inertia is nil at the middle of the smooth ramp, where the acceleration changes sign), the
yarn tension falls linearly from there to zero at the free end (the friction of what lies
beyond, N(x) = μ ρ_A g (x − x_free)), friction dissipates μ m g × the distance slid, and the
energy balance closes.
"""

import math

import numpy as np
import pytest

from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import load_scene
from test_mesh_tools import MATERIAL, plate, write_scene

H = 1.3                      # mm, ply thickness
RHO_A = 6.3e-10              # t/mm²
L, W, S = 100.0, 20.0, 5.0   # strip length, width, lattice spacing (mm)
G_PRESS = 9.81e6             # mm/s²: 10³ g
PULL = 2.0                   # mm, the clamp's slide
T_END = 0.02                 # s, the smooth ramp's duration
QUIET = {"log": lambda *a, **k: None}


def strip_scene(tmp_path, mu):
    plate(tmp_path / "plate.msh")
    text = f"""
[scene]
name = "pulled_strip"
{MATERIAL}
[[ply]]
name = "strip"
material = "G1151"
size = [{L}, {W}]
origin = [0.0, {-0.5 * W}]
z = {0.5 * H}
warp_angle = 0.0
mesh = {{ kind = "aligned", size = {S}, degree = 1 }}

[[tool]]
name = "plate"
file = "plate.msh"
friction = {mu}

[contact]
method = "kinematic"

[gravity]
acceleration = [0.0, 0.0, {-G_PRESS}]

[[clamp]]
name = "pulled"
ply = "strip"
box = {{ xmin = {L - 0.01}, xmax = {L + 1.0} }}
displacement = [{PULL}, 0.0, 0.0]
ramp = "smooth"

[solver]
end_time = {T_END}
yarn_tension = "implicit"
yarn_tension_tolerance = 1e-9
yarn_tension_max_sweeps = 1000
history_points = 41
progress_interval = 0.0

[output]
frames = 0
"""
    return write_scene(tmp_path / "strip.toml", text)


@pytest.fixture(scope="module")
def pulled(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pulled")
    return run_scene(strip_scene(tmp, 0.3), output=tmp / "out", **QUIET)


def test_pulled_strip_friction_force(pulled):
    """The clamp's force at the middle of the ramp is μ m_free g, m_free = ρ_A W (L − S/2)
    (the free nodes: the clamped column's lumped mass is half a cell wide), within 2 %."""
    h = pulled["history"]
    t = np.array(h["time"])
    k = int(np.argmin(np.abs(t - 0.5 * T_END)))
    fx = np.array(h["reactions"]["pulled"])[:, 0]
    friction = 0.3 * RHO_A * W * (L - 0.5 * S) * G_PRESS
    assert abs(fx[k]) == pytest.approx(friction, rel=0.02)


def test_pulled_strip_cost_parts(pulled):
    """results.json performance: the tension's solves (here in rounds with the contact's
    passes) are their own part, not also the contact's: every part ≥ 0 and the parts add up
    to the whole step."""
    perf = pulled["performance"]
    b = perf["breakdown_ns"]
    whole = ("kernel_and_assembly", "contact_search", "contact", "monitoring", "yarn_tension",
             "update", "output")
    assert b["yarn_tension"] > 0.0 and b["contact"] > 0.0
    assert all(b[k] >= 0.0 for k in whole), b
    assert sum(b[k] for k in whole) == pytest.approx(perf["ns_per_element_step"], rel=1e-9)


def test_pulled_strip_tension_and_energy(pulled):
    """At the end (the clamp stopped, the strip held by static friction, which can be less
    than the sliding one) the warp tension lies between 0 (to round-off: nothing pushes the
    strip) and the sliding friction of the free nodes beyond the segment at the clamp over
    the width, μ ρ_A g (L − S);
    W_T − U_T ≥ 0 (backward Euler dissipates, the contact does not stretch the yarns behind
    the tension's back) and U_T is the tension's W_T less that dissipation; friction
    dissipates about μ m g × the slide (within 3 %); the balance closes to 1e-6."""
    yt = pulled["time_step_info"]["yarn_tension"]["strip"]
    lo, hi = yt["tension_range"]["warp"]
    n_clamp = 0.3 * RHO_A * (L - 0.5 * S - 0.5 * S) * G_PRESS   # the last segment's far side
    assert 0.0 < hi <= n_clamp * (1.0 + 1e-3)
    assert lo >= -1e-6 * hi
    c = yt["coupled_contact"]
    # where nodes stick (the ramp's start and end) the rounds converge slowly
    # (docs/implicit-tension.md): a few steps reach the cap, their residual reported
    assert c["unconverged"] <= 0.05 * c["steps"]
    assert c["max_residual"] < 1e-4
    e = pulled["energies"]
    assert e["yarn_tension_dissipation"] >= -1e-6 * e["external"]
    assert e["yarn_tension_energy"] <= e["yarn_tension"] * (1 + 1e-6)
    slid = 0.3 * RHO_A * W * (L - 0.5 * S) * G_PRESS * PULL
    assert e["friction"] == pytest.approx(slid, rel=0.03)
    assert abs(e["balance_error"]) < 1e-6
    assert pulled["contact"]["max_penetration"] < 1e-6 * H


@pytest.mark.slow
def test_hemisphere_short_run_stores_no_more_than_its_work(tmp_path):
    """The one-ply hemisphere (P1 5 mm, the real C11, implicit tension, kinematic contact) to
    0.01 s: the tension's dissipation W_T − U_T ≥ −1e-6 × the external work (solved one after
    the other: U_T = 449 N·mm against W_T = 127, −13 % of the external work), U_T ≤ W_T."""
    scene = load_scene("demos/hemisphere_1ply_implicit.toml",
                       ["solver.end_time=0.01", "output.frames=0", "solver.progress_interval=0"])
    r = run_scene(scene, output=tmp_path / "out", **QUIET)
    e = r["energies"]
    assert e["yarn_tension_dissipation"] >= -1e-6 * e["external"]
    assert 0.0 <= e["yarn_tension_energy"] <= e["yarn_tension"]
    assert abs(e["balance_error"]) < 1e-5
