r"""The capstan (Euler–Eytelwein) equation for a warp strip pulled over a fixed rigid cylinder
with Coulomb friction: the implicit yarn tension (docs/implicit-tension.md) with the kinematic
tool contact (physics/contact/kinematic.py), and with the penalty contact.

A strip wrapped over a cylinder by an angle θ and sliding over it (every point of the wrap
moving the same way) has, quasi-statically and without bending stiffness,

    dT/dφ = μ T   on the wrap   ⇒   T_pull / T_hold = exp(μ θ),

whatever the radius. Set-up: a P1 aligned warp strip (2 cells wide, spacing S = 2 mm, no
bending stiffness, no gravity) is held by a fixed clamp at one end (the hold end, its reaction
T_hold) and pulled along its straight span by a clamp at the other (the pull end, T_pull), at
constant speed (linear ramp). Starting from no tension, the whole wrap slides from the first
step on: in a stick zone the tension could not change, and the tension at the hold end of the
wrap is that of the hold span, which the pull stretches, so the wrap slides everywhere and the
ratio holds at every instant of the pull. The elastic strip gives the tension level too: the
clamp's travel δ(t) is the strip's whole stretch, ∫ N/C ds over the hold span L_h, the wrap
(N = N_h e^{μφ}, length ρθ) and the pull span L_p:

    δ = (N_h / C) [L_h + ρ (e^{μθ} − 1)/μ + L_p e^{μθ}]   ⇒   T_hold = N_h W.

How the scene is made (the scene format cannot say it: a ply starts flat, a clamp has one
motion, there is no cylinder tool). The cylinder is the shank of the analytic punch
(tools/analytic.py Punch: an exact cylinder, radial normals), its axis vertical; the strip is
wrapped around it in a horizontal plane, its width along z, by setting the positions of the
flat ply's nodes (and the clamps' reference positions) before the solver is made: the hold span
tangent at φ = 0, m chords of length S on the wrap whose vertices lie on the circle of radius
ρ = S / (2 sin(θ/2m)) (so every yarn segment has its rest length: no strain at the start), the
pull span tangent at φ = θ. The cylinder's radius is ρ − h/2: the nodes' mid-surface lies on
the offset surface.

Tolerances (all measured in the sliding phase t ≥ 0.4 T, once the start of the pull, a jump of
the clamp's velocity, has gone):

* the lattice: the strip is a polygon turning by α = θ/m at each wrap node; a sliding node with
  the normal along the bisector of its two segments passes the tension on by
  (1 + μ tan(α/2))/(1 − μ tan(α/2)) = exp(μα (1 + (1 + μ²) α²/12 + …)), so the product over the
  wrap is exp(μθ) to a relative μθ(1 + μ²)α²/12 ≤ 6·10⁻⁴ (α ≈ 0.1); the two end nodes, which
  turn by α/2 with the radial normal α/4 off the bisector, change it by ±(1 + μ²)α²/8 each,
  of opposite signs (≤ 3·10⁻³ while the strip slides them off their places);
* the inertia: at constant clamp speed v = 40 mm/s the accelerations are the centripetal
  v²/ρ ≤ 80 mm/s² of a strip of 4·10⁻⁷ t against tensions of 0.1–1 N (10⁻⁴);
* the tension's line solve to a strain of 10⁻⁹ (10⁻⁸ N/mm).

So the ratio is asserted to 1 % (measured within 0.25 %). The tension level changes at first
order in the strain (≤ 3 %: the spans' lengths, the material slid onto the wrap), asserted to
3 % (measured within 0.9 %), and only with the kinematic contact: the penalty springs let the
strip sink into the cylinder by F/k ≈ 0.4 mm at the large step, which shortens the wrap's path
and lowers the tension by 34–43 % (not its ratio: the capstan ratio does not depend on the
radius).

The stiffness, the step and the thickness. C11 is scaled to 10 N/mm: at the real 10⁴ N/mm the
coupled rounds of tension solve and contact pass (docs/implicit-tension.md, "With kinematic
contact") do not converge on the wrap, whose normal force is the tension's own pull (θ = π, a
0.1 mm pull over 2 ms, cap 1000: 21 of 23 steps at the cap, residual 6·10⁻³, 7 s a step; at
the default cap of 50 the tensions are a fifth of those at 1000 and U_T exceeds W_T). At
10 N/mm they converge in 85–95 rounds a step on average (at most about 200). Both contacts run
at the implicit scheme's own step (limited by the shear, 8.8·10⁻⁵ s, 9.6 times the explicit
tension's bound at this C11) with the G1151 thickness h = 1.3 mm. A thin ply (h = 0.2 mm) at
that step got a ratio of 1.78 against exp(0.2 π) = 1.874 once the strip had slid about 1 mm:
three sliding nodes at the hold end of the wrap carried friction of 0.03 N_n instead of μ N_n
(their normal force right). The cause was the band 10⁻³ h within which a node counts as touching
the tool: the last pass of the coupled rounds (physics/contact/kinematic.py,
kinematic_tool_contact_accumulated) skipped a node whose gap was above the band before it looked
at the step's normal impulse, so a node pushed in an earlier round and lifted off by the next
tension solve (2–4·10⁻⁴ mm, above the 2·10⁻⁴ mm band of the 0.2 mm ply) did not get its friction
taken again on its final velocity. The band now applies only to nodes with no normal impulse in
the step so far, and the thin ply is tested both at a fourth of the step and at the full step
(:func:`test_capstan_thin_ply_at_the_full_implicit_step`).
"""

import math

import numpy as np
import pytest
from mpi4py import MPI

from fenicsx_drape.model.build import build_clamps, build_plies
from fenicsx_drape.scene import ContactSpec, load_scene
from fenicsx_drape.solver.loop import ExplicitSolver
from fenicsx_drape.tools.analytic import Punch
from fenicsx_drape.tools.motion import Tool
from test_mesh_tools import write_scene

H = 1.3                   # mm, ply thickness (G1151; the contact offset is h/2)
THIN = 0.2                # mm, a thin ply's
S = 2.0                   # mm, lattice spacing
W = 2 * S                 # mm, strip width: two cells
RHO_A = 6.3e-10           # t/mm²
C11 = 10.0                # N/mm: 1e4 × tension_stiffness_scaling 1e-3, strains of a few %
SPAN = 10                 # cells in each straight span (hold and pull)
RADIUS = 20.0             # mm, the wrap's radius aimed at (ρ follows from θ and S)
PULL = 2.0                # mm, the pull clamp's travel
T_END = 0.05              # s: 40 mm/s
SMALL_STEP = 2e-5         # s: a fourth of the implicit scheme's step (the thin ply's)
QUIET = {"log": lambda *a, **k: None}


def wrap_geometry(theta):
    """(m, ρ): the number of chords on the wrap (about RADIUS θ / S) and the radius of the
    circle through their vertices when each chord is S long."""
    m = max(1, round(theta * RADIUS / S))
    return m, S / (2.0 * math.sin(0.5 * theta / m))


def wrapped(points, theta):
    """The wrapped position of reference points (n, 3) of the strip [0, L] × [−W/2, W/2]: X
    along the strip (the hold span on y = ρ towards φ = 0, m chords with vertices ρ(sin φ_j,
    cos φ_j), φ_j = j θ/m, then the pull span along (cos θ, −sin θ)); Y becomes the height z."""
    m, rho = wrap_geometry(theta)
    P = np.asarray(points, dtype=float)
    s = P[:, 0] - SPAN * S                    # arc length from the hold span's tangent point
    out = np.empty_like(P)
    dphi = theta / m
    for k, (sk, y) in enumerate(zip(s, P[:, 1])):
        if sk <= 0.0:
            p = (sk, rho)
        elif sk < m * S:
            j = min(int(sk // S), m - 1)
            f = sk / S - j
            a = np.array([math.sin(j * dphi), math.cos(j * dphi)]) * rho
            b = np.array([math.sin((j + 1) * dphi), math.cos((j + 1) * dphi)]) * rho
            p = a + f * (b - a)
        else:
            e = sk - m * S
            p = (rho * math.sin(theta) + e * math.cos(theta),
                 rho * math.cos(theta) - e * math.sin(theta))
        out[k] = (p[0], p[1], y)
    return out


def capstan_scene(tmp_path, theta, method, time_step, thickness):
    m, _ = wrap_geometry(theta)
    L = (2 * SPAN + m) * S
    text = f"""
[scene]
name = "capstan"

[material.strip]
areal_density = {RHO_A}
thickness = {thickness}
C11 = 10000.0
C22 = 10000.0
C12 = 0.088

[[ply]]
name = "strip"
material = "strip"
size = [{L}, {W}]
origin = [0.0, {-0.5 * W}]
warp_angle = 0.0
mesh = {{ kind = "aligned", size = {S}, degree = 1 }}

[[clamp]]
name = "hold"
box = {{ xmax = 0.01 }}

[[clamp]]
name = "pull"
box = {{ xmin = {L - 0.01} }}
displacement = [{PULL * math.cos(theta)}, {-PULL * math.sin(theta)}, 0.0]
ramp = "linear"

[solver]
end_time = {T_END}
time_step = {time_step}
tension_stiffness_scaling = {C11 / 10000.0}
yarn_tension = "implicit"
yarn_tension_tolerance = 1e-9
yarn_tension_max_sweeps = 1000
history_points = 41
progress_interval = 0.0

[output]
frames = 0
"""
    return write_scene(tmp_path / f"capstan_{method}.toml", text)


def run_capstan(tmp_path, theta, mu, method="kinematic", time_step=0.0, thickness=H):
    """Build the wrapped strip and the cylinder, pull, return the solver's RunResult
    (``time_step`` 0: the implicit scheme's own step)."""
    comm = MPI.COMM_WORLD
    scene = load_scene(capstan_scene(tmp_path, theta, method, time_step, thickness))
    plies = build_plies(scene, comm, QUIET["log"])
    ply = plies[0]
    ply.x.reshape(-1, 3)[:] = wrapped(ply.X.reshape(-1, 3), theta)
    clamps = build_clamps(scene, plies, comm)
    for c in clamps:
        c.X = wrapped(c.X, theta)
    _, rho = wrap_geometry(theta)
    R = rho - 0.5 * thickness
    cylinder = Punch(radius=R, shank_length=100.0, z_tip=-50.0 - R)   # shank: −50 < z < 50
    tools = [Tool("cylinder", cylinder, motion="fixed", friction=mu)]
    solver = ExplicitSolver(comm, plies, clamps, scene.gravity, scene.solver, tools=tools,
                            contact_spec=ContactSpec(method=method), tool_friction=mu,
                            thickness=[thickness], **QUIET)
    return solver.run()


def sliding_phase(result):
    """(t, T_hold, T_pull) at the history samples of t ≥ 0.4 T."""
    h = result.history
    t = np.array(h["time"])
    hold = np.linalg.norm(np.array(h["reactions"]["hold"]), axis=1)
    pull = np.linalg.norm(np.array(h["reactions"]["pull"]), axis=1)
    k = t >= 0.4 * T_END
    return t[k], hold[k], pull[k]


def quasi_static_hold_tension(t, theta, mu):
    """T_hold = N_h W with δ(t) = (N_h/C) [L_h + ρ (e^{μθ} − 1)/μ + L_p e^{μθ}] (module
    docstring), δ = PULL t/T."""
    _, rho = wrap_geometry(theta)
    e = math.exp(mu * theta)
    length = SPAN * S + rho * (e - 1.0) / mu + SPAN * S * e
    return C11 * W * PULL * (t / T_END) / length


CASES = [(0.5 * math.pi, 0.2), (0.5 * math.pi, 0.3), (math.pi, 0.2), (math.pi, 0.3)]


def assert_capstan(r, theta, mu, level=True):
    """The ratio exp(μθ) to 1 % at every sample of the sliding phase; with ``level`` T_hold the
    elastic strip's quasi-static tension to 3 %, no penetration, the energy balance and the
    coupled rounds converged."""
    t, hold, pull = sliding_phase(r)
    np.testing.assert_allclose(pull / hold, math.exp(mu * theta), rtol=0.01)
    if level:
        np.testing.assert_allclose(hold, quasi_static_hold_tension(t, theta, mu), rtol=0.03)
        assert r.terms["contact"]["max_penetration"] < 1e-6
        assert abs(r.energies["balance_error"]) < 1e-6
        coupled = r.time_step_info["yarn_tension"]["strip"]["coupled_contact"]
        assert coupled["max_residual"] < 1e-6


@pytest.mark.parametrize("theta,mu", CASES)
def test_capstan_kinematic(tmp_path, theta, mu):
    """Kinematic contact, implicit tension, at the scheme's own step: T_pull/T_hold = exp(μθ),
    T_hold the quasi-static tension of the elastic strip."""
    assert_capstan(run_capstan(tmp_path, theta, mu), theta, mu)


@pytest.mark.parametrize("theta,mu", [(0.5 * math.pi, 0.3), (math.pi, 0.2)])
def test_capstan_penalty(tmp_path, theta, mu):
    """Penalty contact, implicit tension, at the scheme's own step: the ratio exp(μθ) (the
    tension level is lower: the springs' penetration shortens the wrap, module docstring)."""
    assert_capstan(run_capstan(tmp_path, theta, mu, method="penalty"), theta, mu, level=False)


def test_capstan_thin_ply_at_a_fourth_of_the_step(tmp_path):
    """A 0.2 mm ply, θ = π, μ = 0.3, kinematic contact at a fourth of the implicit step."""
    r = run_capstan(tmp_path, math.pi, 0.3, time_step=SMALL_STEP, thickness=THIN)
    assert_capstan(r, math.pi, 0.3)


def test_capstan_thin_ply_at_the_full_implicit_step(tmp_path):
    """A 0.2 mm ply, θ = π, μ = 0.2 at the implicit scheme's own step (8.8·10⁻⁵ s): the ratio
    exp(μθ) as at a fourth of the step or for the 1.3 mm ply (a node lifted above the contact
    band by a later tension solve keeps the cone of its normal impulse of the step)."""
    r = run_capstan(tmp_path, math.pi, 0.2, thickness=THIN)
    assert_capstan(r, math.pi, 0.2, level=False)
