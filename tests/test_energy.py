"""Conservation laws of the explicit loop: energy balance, free fall under gravity, reactions.

W_ext = W_int + K + W_damping must hold to round-off for the discrete bookkeeping of
solver.py (forces at tₙ times the displacement over [t_{n−½}, t_{n+½}], K at half steps);
a free ply falls as z = −½ g t² (central differences: exactly ½ g tₙ (tₙ + Δt)); and the
clamps' reactions balance the weight of a hanging ply once it is at rest.
"""

import numpy as np
import pytest

from fenicsx_drape.run import prepare
from fenicsx_drape.scene import validate
from fenicsx_drape.solver.time_step import set_time_step

G = 9810.0


def scene(clamps, damping=0.0, end_time=2e-3, mass_scaling=1.0, degree=1):
    data = {
        "scene": {"name": "energy"},
        "material": {"m": {"areal_density": 6.3e-10, "thickness": 1.3, "C11": 100.0, "C22": 100.0,
                           "C12": [0.088, -0.83, 2.92, -4.01, 2.03]}},
        "ply": [{"name": "p", "material": "m", "size": [40.0, 20.0], "warp_angle": 30.0,
                 "mesh": {"kind": "aligned", "size": 4.0, "degree": degree}}],
        "clamp": clamps,
        "gravity": {"acceleration": [0.0, 0.0, -G]},
        "solver": {"end_time": end_time, "damping": damping, "mass_scaling": mass_scaling,
                   "progress_interval": 0.0},
        "output": {"frames": 0},
    }
    return validate(data, "energy.toml")


@pytest.mark.parametrize("damping,degree", [(0.0, 1), (300.0, 1), (300.0, 2)])
def test_energy_balance_to_round_off(damping, degree):
    """A ply clamped on one edge, its other edge pulled and twisted, sagging under gravity."""
    clamps = [{"name": "fixed", "box": {"xmax": 0.01}},
              {"name": "moving", "box": {"xmin": 39.99}, "displacement": [0.5, 0.0, -3.0],
               "rotation": {"axis": [1.0, 0.0, 0.0], "angle": 20.0}, "affine": {
                   "matrix": [[1.0, 0.0], [0.0, 1.0]], "center": [40.0, 10.0]}}]
    solver = prepare(scene(clamps, damping, degree=degree), log=lambda *a, **k: None)
    r = solver.run()
    e = r.energies
    assert e["external"] > 0 and e["internal"] > 0 and e["kinetic"] > 0
    if damping:
        assert e["damping"] > 0
    assert abs(e["balance_error"]) < 1e-9, e


def test_free_fall():
    solver = prepare(scene([], end_time=5e-3), log=lambda *a, **k: None)
    r = solver.run()
    st = solver.plies[0]
    z = st.ply.x.reshape(-1, 3)[:st.ply.n_owned, 2]
    t, dt = solver.time, solver.dt
    exact = -0.5 * G * t * (t + dt)          # central differences from rest: ½ g tₙ(tₙ + Δt)
    assert np.allclose(z, exact, rtol=1e-9, atol=0)
    assert abs(exact + 0.5 * G * t * t) < 2 * dt / t * abs(exact)
    # the ply does not deform: no internal energy, external work = kinetic energy
    e = r.energies
    assert abs(e["internal"]) < 1e-9 * e["external"]
    assert e["kinetic"] == pytest.approx(e["external"], rel=1e-9)


def test_hanging_ply_reaction_balances_its_weight():
    """Clamped along both long edges, damped to rest: the reactions carry the weight m g."""
    clamps = [{"name": "bottom", "box": {"ymax": 0.01}}, {"name": "top", "box": {"ymin": 19.99}}]
    solver = prepare(scene(clamps, damping=800.0, end_time=0.03), log=lambda *a, **k: None)
    r = solver.run()
    weight = 6.3e-10 * 40.0 * 20.0 * G
    fz = r.reactions["bottom"][2] + r.reactions["top"][2]
    assert fz == pytest.approx(weight, rel=1e-3)
    assert r.energies["kinetic"] < 1e-6 * r.energies["internal"]


class _LowerTheStep:
    """A step hook that lowers the step to 0.6 of itself once, at ``at``."""

    def __init__(self, at):
        self.at = at

    def start(self, solver):
        pass

    def __call__(self, solver, sampled):
        if solver.step == self.at:
            remaining = solver.spec.end_time - solver.time
            n = int(np.ceil(remaining / (0.6 * solver.dt)))
            set_time_step(solver, remaining / n, solver.step + n)


def test_energy_balance_to_round_off_across_a_step_change():
    """The step lowered in mid-run (time_step.set_time_step, as follow_stable_step does): the
    velocity of the first new step advances over ½(Δt_old + Δt_new), the time between the half
    steps, and the balance W_ext = W_int + K + W_damping still holds to round-off; the run ends
    at end_time."""
    clamps = [{"name": "fixed", "box": {"xmax": 0.01}},
              {"name": "moving", "box": {"xmin": 39.99}, "displacement": [0.5, 0.0, -3.0]}]
    solver = prepare(scene(clamps, 300.0, degree=2), log=lambda *a, **k: None)
    n0 = solver.dt_info["steps"]
    r = solver.run(step_hook=_LowerTheStep(n0 // 3))
    e = r.energies
    assert r.steps > n0
    assert solver.time == pytest.approx(solver.spec.end_time, rel=1e-12)
    assert e["external"] > 0 and e["kinetic"] > 0
    assert abs(e["balance_error"]) < 1e-9, e


def test_free_fall_across_a_step_change():
    """Constant acceleration: central differences keep v_{n+½} = −g (t_{n+½} + ½Δt₀) at every
    half step (t_{n+½} the middle of the last step, from rest), also across a change of the
    step, because the first new velocity advances over the time between the two half steps
    ½(Δt_old + Δt_new) (an update over Δt_new alone would shift it by ¼ g Δt₀ here)."""
    solver = prepare(scene([], end_time=5e-3), log=lambda *a, **k: None)
    dt0 = solver.dt
    solver.run(step_hook=_LowerTheStep(solver.dt_info["steps"] // 2))
    assert solver.dt < 0.7 * dt0
    st = solver.plies[0]
    vz = st.v.reshape(-1, 3)[:st.ply.n_owned, 2]
    t_mid = solver.time - 0.5 * solver.dt
    assert np.allclose(vz, -G * (t_mid + 0.5 * dt0), rtol=1e-9, atol=0)


@pytest.mark.parametrize("with_contact,with_bending", [(False, False), (True, False),
                                                       (False, True), (True, True)])
def test_fused_free_ply_step_equals_the_separate_loops(with_contact, with_bending):
    """solver.free_ply_step (a ply no clamp holds: the update and the energy increments in one
    pass) against the loops it replaces: central_difference_step with f = f_ext + f_c, then
    accumulate_energy and the bending and contact work_increment. Positions and velocities to
    1 ulp-level, the energy increments to 1e-13 of their scale, the ghost entries untouched."""
    from fenicsx_drape.solver.integrator import (accumulate_energy, central_difference_step,
                                                 free_ply_step, work_increment)

    rng = np.random.default_rng(5)
    n, n3 = 3 * 401, 3 * 380                       # 21 ghost nodes after the owned ones
    x, v, f_int, f_ext, f_c, f_bend = (rng.standard_normal(n) for _ in range(6))
    mass = rng.uniform(0.5, 2.0, n)
    dt, dt_x, damping = 1e-3, 1.1e-3, 40.0
    ref = [x.copy(), v.copy(), np.zeros(n)]
    acc_ref = np.zeros(3)
    f = f_ext + f_c if with_contact else f_ext
    central_difference_step(ref[0], ref[1], ref[2], f_int, f, 1.0 / mass, dt, damping, n3, dt_x)
    accumulate_energy(f_int, f_ext, mass, ref[2], ref[1], np.zeros(n, dtype=np.bool_), damping,
                      dt, n3, acc_ref)
    w_ref = (work_increment(f_bend, ref[2], ref[1], dt, n3) if with_bending else 0.0,
             work_increment(f_c, ref[2], ref[1], dt, n3) if with_contact else 0.0)
    mine = [x.copy(), v.copy(), np.full(n, 7.0)]
    acc = np.zeros(3)
    w = free_ply_step(mine[0], mine[1], mine[2], f_int, f_ext, f_c, f_bend, 1.0 / mass, mass, dt,
                      damping, n3, dt_x, with_contact, with_bending, acc)
    for a, b in zip(mine, ref):
        np.testing.assert_allclose(a[:n3], b[:n3], rtol=1e-14, atol=1e-16)
    np.testing.assert_array_equal(mine[0][n3:], x[n3:])
    np.testing.assert_array_equal(mine[1][n3:], v[n3:])
    assert (mine[2][n3:] == 7.0).all()
    # each sum against the sum of its terms' magnitudes (the round-off of a reordering)
    v_mid = 0.5 * (ref[2][:n3] + ref[1][:n3])
    d = dt * v_mid
    terms = [f_int[:n3] * d, f_ext[:n3] * d, damping * mass[:n3] * v_mid * d, f_bend[:n3] * d,
             f_c[:n3] * d]
    scale = [float(np.abs(t).sum()) for t in terms]
    for got, want, s in zip([*acc, *w], [*acc_ref, *w_ref], scale):
        assert abs(got - want) <= 1e-13 * s, (got, want, s)
    assert (w[0] != 0.0) == with_bending and (w[1] != 0.0) == with_contact
