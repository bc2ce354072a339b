r"""Unit tests of the penalty contact kernels (fenicsx_drape/physics/contact/) in isolation.

Each check is against an expectation derived here, not from the module's helpers: static
equilibrium k·p = m g, the Coulomb limit μ m g and μ N × slip distance, the central-difference
stability limit (ω Δt)² = 4 s² + α ≤ 4, Newton's third law (Σ forces = 0), and a brute-force
point–triangle distance search written independently (plane projection / segment distances).

The time loops mirror the solver's damped central differences (solver.central_difference_step)
with forces evaluated at x_{n+1} and relative velocity v_{n+½}; they are numba-compiled here so
that 10⁵ steps take milliseconds. No dolfinx.
"""

import math

import numba
import numpy as np
import pytest

from fenicsx_drape.physics.contact.law import (ACC_FRICTION, N_ACC, N_STATS, STAT_ACTIVE,
                                               STAT_ENERGY, STAT_FX, STAT_FY, STAT_FZ,
                                               STAT_MAX_PENETRATION)
from fenicsx_drape.physics.contact.penalty import ALPHA_TOOL, penalty_bound
from fenicsx_drape.physics.contact.ply_contact import (ContactPair, closest_weights,
                                                       neighbour_pairs, surface_triangles)
from fenicsx_drape.physics.contact.tool_contact import ToolContact, tool_contact

G = 9810.0                 # mm/s²
M = 4.0e-9                 # t: one node of a 2.5 mm G1151 lattice
DT = 8.0e-7                # s: a membrane-limited step
OFFSET = 0.65              # half of 1.3 mm


# --------------------------------------------------------------------------------------------
# drivers
# --------------------------------------------------------------------------------------------

@numba.njit
def _point_on_plane(n_steps, x, v, m, f_hist, dt, damping, normal, origin, offset,
                    alpha_n, alpha_t, mu, zeta, ft, stamp, out):
    """One point mass against the plane through ``origin`` with unit ``normal``, external
    force f_hist[s] (n_steps, 3) over step s (from t = s Δt), mass-proportional damping.
    Records per step into ``out``: [t, gap, slip flag (friction dissipation grew), f_c·n,
    friction dissipation, stored contact energy]. Returns the solver-style works
    [W_ext, W_contact] and the final stats/acc."""
    nodes = np.zeros(1, dtype=np.int64)
    gap = np.zeros(1)
    nrm = normal.reshape(1, 3).copy()
    vtool = np.zeros((1, 3))
    mass = np.full(3, m)
    area = np.ones(1)
    f = np.zeros(3)
    fext = np.zeros(3)
    pressure = np.zeros(1)
    stats = np.zeros(N_STATS)
    acc = np.zeros(N_ACC)
    v_old = np.zeros(3)
    works = np.zeros(2)
    a = 1.0 - 0.5 * damping * dt
    b = 1.0 / (1.0 + 0.5 * damping * dt)
    # forces at t0
    gap[0] = (x[0] - origin[0]) * normal[0] + (x[1] - origin[1]) * normal[1] + \
        (x[2] - origin[2]) * normal[2]
    tool_contact(nodes, gap, nrm, v, vtool, mass, area, dt, offset, alpha_n, alpha_t,
                         mu, zeta, ft, stamp, np.int64(0), f, pressure, stats, acc)
    for s in range(n_steps):
        t = s * dt
        for i in range(3):
            fext[i] = f_hist[s, i]
        for i in range(3):
            v_old[i] = v[i]
            v[i] = (a * v[i] + dt / m * (fext[i] + f[i])) * b
            x[i] += dt * v[i]
        for i in range(3):
            d = 0.5 * dt * (v_old[i] + v[i])
            works[0] += fext[i] * d
            works[1] += f[i] * d
        d_before = acc[0]
        f[:] = 0.0
        pressure[0] = 0.0
        gap[0] = (x[0] - origin[0]) * normal[0] + (x[1] - origin[1]) * normal[1] + \
            (x[2] - origin[2]) * normal[2]
        tool_contact(nodes, gap, nrm, v, vtool, mass, area, dt, offset, alpha_n,
                             alpha_t, mu, zeta, ft, stamp, s + 1, f, pressure, stats, acc)
        out[s, 0] = t + dt
        out[s, 1] = gap[0] - offset
        out[s, 2] = 1.0 if acc[0] > d_before else 0.0
        out[s, 3] = f[0] * normal[0] + f[1] * normal[1] + f[2] * normal[2]
        out[s, 4] = acc[0]
        out[s, 5] = stats[STAT_ENERGY]
    return works, stats, acc


def run_point(n_steps, x0, f_ext, ramp=np.zeros(3), damping=0.0, normal=(0.0, 0.0, 1.0),
              alpha_n=0.25, alpha_t=0.25, mu=0.3, zeta=0.0, m=M, dt=DT, offset=OFFSET,
              f_hist=None):
    """The point mass of :func:`_point_on_plane` from x0 at rest under f_ext + t·ramp, or
    under the force history ``f_hist`` (n_steps, 3) when given."""
    x = np.array(x0, dtype=float)
    v = np.zeros(3)
    ft = np.zeros((1, 3))
    stamp = np.full(1, -2, dtype=np.int64)
    out = np.zeros((n_steps, 6))
    if f_hist is None:
        t = dt * np.arange(n_steps)[:, None]
        f_hist = np.asarray(f_ext, float)[None, :] + t * np.asarray(ramp, float)[None, :]
    works, stats, acc = _point_on_plane(n_steps, x, v, m, np.ascontiguousarray(f_hist, float),
                                        dt, damping, np.asarray(normal, float), np.zeros(3),
                                        offset, alpha_n, alpha_t, mu, zeta, ft, stamp, out)
    return x, v, out, works, stats, acc


# --------------------------------------------------------------------------------------------
# (a) resting on a flat tool
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("damping, zeta", [(0.5 * math.sqrt(0.25) / DT, 0.0), (0.0, 0.5)])
def test_rest_penetration_is_mg_over_k(damping, zeta):
    """Static equilibrium: k p = m g with k = α m/Δt², i.e. p = m g Δt²/(α m); the contact
    force balances the weight. Damped by the integrator (mass-proportional) or by the contact's
    normal damping."""
    alpha = 0.25
    k = alpha * M / DT ** 2
    x, v, out, works, stats, acc = run_point(3000, [0.0, 0.0, OFFSET], [0.0, 0.0, -M * G],
                                             damping=damping, alpha_n=alpha, zeta=zeta)
    p_expected = M * G / k
    p = -out[-1, 1]
    assert p == pytest.approx(p_expected, rel=1e-2)
    assert stats[STAT_MAX_PENETRATION] == pytest.approx(p_expected, rel=1e-2)
    assert stats[STAT_FZ] == pytest.approx(M * G, rel=1e-2)
    assert stats[STAT_ACTIVE] == 1
    assert abs(stats[STAT_FX]) + abs(stats[STAT_FY]) < 1e-12 * M * G
    print(f"p k/(m g) = {p / p_expected:.6f}, F_z/(m g) = {stats[STAT_FZ] / (M * G):.6f}")


# --------------------------------------------------------------------------------------------
# (b) sliding block: Coulomb limit and dissipation
# --------------------------------------------------------------------------------------------

def _rotation(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


@pytest.mark.parametrize("Q", [np.eye(3), _rotation([1.0, 2.0, 0.5], 0.7)],
                         ids=["flat", "tilted"])
def test_block_sticks_then_slips_at_coulomb_limit(Q):
    """F(t) = r t tangential, weight m g normal (both rotated by Q with the tool plane):
    stick while F < μ m g, slip starts at F = μ m g (within 2 %); while sliding, friction
    dissipation = μ N × slip distance; the contact work closes with stored energy +
    dissipation."""
    mu, alpha = 0.3, 0.25
    k = alpha * M / DT ** 2
    n = Q @ np.array([0.0, 0.0, 1.0])
    e_t = Q @ np.array([1.0, 0.0, 0.0])
    limit = mu * M * G
    n_ramp = 4000                                  # steps to reach the limit
    rate = limit / (n_ramp * DT)
    x0 = (OFFSET - M * G / k) * n                  # start at the static penetration
    n_steps = 2 * n_ramp
    x, v, out, works, stats, acc = run_point(
        n_steps, x0, -M * G * n, ramp=rate * e_t, normal=n, alpha_n=alpha, alpha_t=alpha, mu=mu)
    slip = out[:, 2] > 0
    first = int(np.argmax(slip))
    assert slip.any() and not slip[:first].any()
    F_onset = rate * (out[first, 0] - DT)          # the force that acted over that step
    assert F_onset == pytest.approx(limit, rel=2e-2)
    # the normal force stays the weight (no coupling), so N = m g during sliding
    assert out[first:, 3].mean() == pytest.approx(M * G, rel=1e-6)
    assert np.all(slip[first + 1:])                # ramp keeps growing: it keeps sliding
    # dissipation from the onset on, against μ N × the distance slid since x(first) (the
    # stick spring's elastic part, < μ p = 8e-9 mm, is negligible next to the 5e-3 mm slide)
    D_slide = acc[ACC_FRICTION] - out[first - 1, 4]
    x_first, *_ = run_point(first, x0, -M * G * n, ramp=rate * e_t, normal=n, alpha_n=alpha,
                            alpha_t=alpha, mu=mu)
    slide = float((x - x_first) @ e_t)
    assert slide > 1e-3
    # stuck until then: only the stick spring's elastic stretch F/k_t (k_t = k here)
    assert 0.0 < float(x_first @ e_t) <= 1.01 * limit / k
    assert D_slide == pytest.approx(mu * M * G * slide, rel=1e-4)
    # energy: W_ext + W_c = K (integrator identity); −W_c = ΔE_contact + D up to the
    # half-step boundary term −½ Δt μN v_end (solver's Δₙ centred on tₙ, the kernel's
    # increment x_{n+1} − x_n): it does not accumulate
    W_ext, W_c = works
    K = 0.5 * M * float(v @ v)
    assert W_ext + W_c == pytest.approx(K, rel=1e-9)
    E0 = 0.5 * k * (M * G / k) ** 2
    D = acc[ACC_FRICTION]
    residual = -W_c - (out[-1, 5] - E0 + D)
    assert abs(residual) < 1e-3 * D
    assert residual == pytest.approx(-0.5 * DT * limit * float(v @ e_t), rel=2e-2)
    print(f"onset F/(mu m g) = {F_onset / limit:.5f}, D/(mu N s) = "
          f"{D_slide / (mu * M * G * slide):.7f}, contact work residual {residual / D:.2e} "
          f"(boundary term {-0.5 * DT * limit * float(v @ e_t) / D:.2e})")


def _varying_press(load, n_steps, dt=DT):
    """Normal load N(t) and tangential push F(t) over the steps: "ramp": a press ramped up to
    3 m g and down again, vibrating ±60 % with a period of 40 steps, and a push 1.2 μ m g
    (slips while μN < F, sticks while above); "oscillation": a press oscillating ±90 % about
    m g with a period of 400 steps and a push μ m g (stick–slip)."""
    t = dt * np.arange(n_steps)
    T = n_steps * dt
    mu = 0.3
    if load == "ramp":
        N = M * G * (1 + 2 * np.sin(np.pi * t / T) ** 2) \
            * (1 + 0.6 * np.sin(2 * np.pi * t / (40 * dt)))
        F = np.full(n_steps, 1.2 * mu * M * G)
    else:
        N = M * G * (1 + 0.9 * np.sin(2 * np.pi * t / (400 * dt)))
        F = np.full(n_steps, mu * M * G)
    return N, F, mu


@pytest.mark.parametrize("load, Q", [("ramp", np.eye(3)), ("oscillation", np.eye(3)),
                                     ("ramp", _rotation([1.0, 2.0, 0.5], 0.7))],
                         ids=["ramp-flat", "oscillation-flat", "ramp-tilted"])
def test_energy_balance_under_varying_normal_load(load, Q):
    """A block sliding on a rigid plane (tilted by Q) under a normal load that varies in time
    (:func:`_varying_press`), stick and slip both: W_ext = K + ΔE_contact + D_friction with
    the solver's work convention (force at tₙ times ½Δt(v_{n−½} + v_{n+½})), up to the closed
    form of the half-step boundary term ½Δt f_c·v of the last force (its work, the solver
    counts it at the next step). The dissipation counted as μ f_n Δs, exact only at constant
    f_n, misses it by −1.6e-3 (ramp) and −3.5e-3 (oscillation) of W_ext."""
    n_steps = 20000
    alpha = 0.25
    k = alpha * M / DT ** 2
    n = Q @ np.array([0.0, 0.0, 1.0])
    e_t = Q @ np.array([1.0, 0.0, 0.0])
    N, F, mu = _varying_press(load, n_steps)
    f_hist = -N[:, None] * n[None, :] + F[:, None] * e_t[None, :]
    x0 = (OFFSET - M * G / k) * n                  # at rest at the static penetration of m g
    x, v, out, works, stats, acc = run_point(n_steps, x0, None, normal=n, alpha_n=alpha,
                                             alpha_t=alpha, mu=mu, f_hist=f_hist)
    slip = out[:, 2] > 0
    assert 0.2 < slip.mean() < 0.999               # it slips, and sticks part of the time
    fn = out[:, 3]
    assert fn.min() < 0.5 * M * G and fn.max() > 1.8 * M * G and np.all(fn > 0.0)
    W_ext, _ = works
    K = 0.5 * M * float(v @ v)
    E0 = 0.5 * k * (M * G / k) ** 2
    D = acc[ACC_FRICTION]
    boundary = 0.5 * DT * float(stats[STAT_FX:STAT_FZ + 1] @ v)
    residual = W_ext - (K + out[-1, 5] - E0 + D) - boundary
    assert D > 0.9 * W_ext                          # the push's work goes mostly into friction
    assert abs(residual) < 1e-6 * W_ext, residual / W_ext
    print(f"{load}: slipping {slip.mean():.3f} of the steps, f_n in "
          f"[{fn.min() / (M * G):.2f}, {fn.max() / (M * G):.2f}] m g, D/W_ext = {D / W_ext:.4f}, "
          f"balance residual {residual / W_ext:.2e} W_ext")


def test_stick_state_per_node_and_reset_after_separation():
    """Two candidate nodes, one in contact: pressure = f_n/area only there; its tangential
    spring f_t = −k_t Δu (stick) is forgotten after one evaluation out of contact. The
    friction dissipation is the spring's work on the trapezoidal increments: with
    δ = v Δt, ½(0 + k_t δ)δ + ½(k_t δ + 2k_t δ)δ + ½(2k_t δ + 0)δ = 3 k_t δ² over the two
    evaluations in contact and the one out of it, the stored 2 k_t δ² forgotten."""
    dt, m, area = DT, M, np.array([2.0, 3.0])
    tc = ToolContact(2, mu=0.5, offset=OFFSET)
    k = ALPHA_TOOL * m / dt ** 2
    nodes = np.array([0, 1])
    normal = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    v = np.zeros(6)
    v[0] = 1e-3                                   # node 0 slides slowly in x: stick
    mass = np.full(6, m)
    p = 1e-6

    def ev(step, gap0):
        f, pr = np.zeros(6), np.zeros(2)
        tc.evaluate(nodes, np.array([gap0, OFFSET + 1.0]), normal, v, [0.0, 0.0, 0.0], mass,
                    area, dt, step, f, pr)
        return f, pr

    f, pr = ev(0, OFFSET - p)
    assert tc.n_active == 1 and pr[1] == 0.0 and pr[0] == pytest.approx(k * p / 2.0)
    assert f[0] == pytest.approx(-k * 1e-3 * dt) and f[2] == pytest.approx(k * p)
    f, _ = ev(1, OFFSET - p)
    assert f[0] == pytest.approx(-2 * k * 1e-3 * dt)          # the spring kept stretching
    np.testing.assert_allclose(tc.tool_force, -f.reshape(2, 3).sum(0))
    assert tc.friction_dissipation == 0.0                     # stick: nothing yet
    ev(2, OFFSET + p)                                        # lifts off for one evaluation
    assert tc.n_active == 0
    delta = 1e-3 * dt
    assert tc.friction_dissipation == pytest.approx(3 * k * delta ** 2, rel=1e-12)
    f, _ = ev(3, OFFSET - p)
    assert f[0] == pytest.approx(-k * 1e-3 * dt)             # a new contact: fresh spring
    assert tc.friction_dissipation == pytest.approx(3 * k * delta ** 2, rel=1e-12)


# --------------------------------------------------------------------------------------------
# (c) the penalty bound
# --------------------------------------------------------------------------------------------

@numba.njit
def _membrane_node(n_steps, dt, k_m, m, alpha, z0, v0, mu):
    """A node tied by a 'membrane' spring k_m (all three directions) to an anchor at height
    z0 below a flat tool at z = 0, so that it stays pressed; contact springs k = k_t =
    α m/Δt² (μ large: it sticks, the tangential spring is linear). Returns the deviation
    energy E(t) − E_eq (E with half-step velocities) per step."""
    nodes = np.zeros(1, dtype=np.int64)
    gap = np.zeros(1)
    nrm = np.zeros((1, 3))
    nrm[0, 2] = 1.0
    vtool = np.zeros((1, 3))
    mass = np.full(3, m)
    area = np.ones(1)
    f = np.zeros(3)
    pressure = np.zeros(1)
    stats = np.zeros(N_STATS)
    acc = np.zeros(N_ACC)
    ft = np.zeros((1, 3))
    stamp = np.full(1, -2, dtype=np.int64)
    k = alpha * m / dt ** 2
    z_eq = k_m * z0 / (k_m + k)
    e_eq = 0.5 * k_m * (z_eq - z0) ** 2 + 0.5 * k * z_eq ** 2
    x = np.array([0.0, 0.0, z_eq])
    v = v0.copy()
    anchor = np.array([0.0, 0.0, z0])
    e = np.zeros(n_steps)
    for s in range(n_steps):
        f[:] = 0.0
        gap[0] = x[2]
        tool_contact(nodes, gap, nrm, v, vtool, mass, area, dt, 0.0, alpha, alpha, mu,
                             0.0, ft, stamp, s, f, pressure, stats, acc)
        el = 0.0
        for i in range(3):
            v[i] += dt / m * (f[i] - k_m * (x[i] - anchor[i]))
            el += 0.5 * k_m * (x[i] - anchor[i]) ** 2 + 0.5 * m * v[i] ** 2
            x[i] += dt * v[i]
        e[s] = el + stats[STAT_ENERGY] - e_eq
    return e


SAFETY = 0.9


@pytest.mark.parametrize("alpha_factor, stable", [
    (ALPHA_TOOL / penalty_bound(SAFETY), True),     # the default α = 0.25
    (0.99, True), (1.05, False), (10.0 / penalty_bound(SAFETY), False)],
    ids=["alpha=0.25", "0.99*alpha_max", "1.05*alpha_max", "alpha=10"])
def test_penalty_bound_keeps_the_membrane_step(alpha_factor, stable):
    """Δt = s·2/ω_m (membrane node at its stable step with safety s = 0.9); k = α m/Δt².
    Independent expectation: the linear system is stable iff (ω_m Δt)² + α ≤ 4, i.e. α ≤
    4(1 − s²) = 0.76. 10⁵ steps: bounded energy below the limit, growth above."""
    m, k_m = 1.0, 1.0
    dt = SAFETY * 2.0 / math.sqrt(k_m / m)
    alpha_max = 4.0 * (1.0 - SAFETY ** 2)
    assert penalty_bound(SAFETY) == pytest.approx(alpha_max)
    alpha = alpha_factor * alpha_max
    v0 = np.array([1e-6, 0.0, 1e-6])              # tiny: stays in (linear) contact
    e = _membrane_node(100_000, dt, k_m, m, alpha, -1.0, v0, 1e3)
    e0 = e[0]
    print(f"alpha = {alpha:.4g}: max E/E0 = {np.nanmax(e) / e0:.3g}, final {e[-1] / e0:.3g}")
    if stable:
        assert np.all(np.isfinite(e))
        assert e.max() < 1e4 * e0
        assert e[-10_000:].max() <= 1.01 * e[:10_000].max()    # no growth
    else:
        final = e[-1]
        assert not np.isfinite(final) or final > 1e8 * e0


# --------------------------------------------------------------------------------------------
# (d) ply–ply
# --------------------------------------------------------------------------------------------

def grid_patch(n, h, centre, angle_deg=0.0, z=0.0):
    """An (n+1)² node square patch of spacing h (counter-clockwise triangles), rotated about
    its centre and lifted to z (a number or a function z(x, y))."""
    s = (np.arange(n + 1) - 0.5 * n) * h
    X, Y = np.meshgrid(s, s, indexing="ij")
    c, si = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    px = centre[0] + c * X.ravel() - si * Y.ravel()
    py = centre[1] + si * X.ravel() + c * Y.ravel()
    pz = z(px, py) if callable(z) else np.full(px.size, float(z))
    nid = lambda i, j: i * (n + 1) + j          # noqa: E731
    tri = []
    for i in range(n):
        for j in range(n):
            a, b, cc, d = nid(i, j), nid(i + 1, j), nid(i + 1, j + 1), nid(i, j + 1)
            tri += [[a, b, cc], [a, cc, d]]
    return np.column_stack([px, py, pz]), np.array(tri, dtype=np.int64)


def brute_distance(P, T):
    """dist[i, t] between points P (n, 3) and triangles T (t, 3, 3): the plane distance when
    the projection falls inside, else the smallest distance to the three edges."""
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    d = P[:, None, :] - a[None]                               # (n, t, 3)
    dn = np.einsum("ntk,tk->nt", d, nrm)
    q = d - dn[..., None] * nrm[None]                         # in-plane, relative to a
    e1, e2 = b - a, c - a
    g11, g12, g22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    r1, r2 = np.einsum("ntk,tk->nt", q, e1), np.einsum("ntk,tk->nt", q, e2)
    det = g11 * g22 - g12 ** 2
    l1 = (g22 * r1 - g12 * r2) / det
    l2 = (g11 * r2 - g12 * r1) / det
    inside = (l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1)
    best = np.full(dn.shape, np.inf)
    for p0, p1 in ((a, b), (b, c), (c, a)):
        e = p1 - p0
        w = P[:, None, :] - p0[None]
        t = np.clip(np.einsum("ntk,tk->nt", w, e) / (e * e).sum(1), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(w - t[..., None] * e[None], axis=2))
    return np.where(inside, np.abs(dn), best)


def test_closest_point_on_triangle_matches_brute_force():
    rng = np.random.default_rng(3)
    T = rng.normal(size=(40, 3, 3))
    P = 2.0 * rng.normal(size=(60, 3))
    ref = brute_distance(P, T)
    for i in range(P.shape[0]):
        for t in range(T.shape[0]):
            w = closest_weights(*P[i], *T[t, 0], *T[t, 1], *T[t, 2])
            assert min(w) >= 0.0 and sum(w) == pytest.approx(1.0)
            c = w[0] * T[t, 0] + w[1] * T[t, 1] + w[2] * T[t, 2]
            assert np.linalg.norm(P[i] - c) == pytest.approx(ref[i, t], rel=1e-10, abs=1e-12)


def _pair_arrays(xa, xb, m_a, m_b):
    na, nb = xa.shape[0], xb.shape[0]
    return dict(x_a=xa.ravel().copy(), v_a=np.zeros(3 * na), x_b=xb.ravel().copy(),
                v_b=np.zeros(3 * nb), mass_a=np.full(3 * na, m_a), mass_b=np.full(3 * nb, m_b),
                area_a=np.ones(na), f_a=np.zeros(3 * na), f_b=np.zeros(3 * nb),
                p_a=np.zeros(na))


def _evaluate(pair, d, dt, step):
    pair.evaluate(d["x_a"], d["v_a"], d["x_b"], d["v_b"], d["mass_a"], d["mass_b"], d["area_a"],
                  dt, step, d["f_a"], d["f_b"], d["p_a"])


def test_single_triangle_reaction_uses_barycentric_weights():
    """Node over a triangle at barycentric (0.6, 0.25, 0.15), penetration p, sliding with
    v_rel: F = k p n_T + (−k_t v_rel Δt) on the node, −w_j F on the triangle's nodes, with
    k = α/(Δt² (1/m_a + 1/m_b))."""
    xb = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    tri = np.array([[0, 1, 2]])
    p, h = 1e-4, 0.65
    xa = np.array([[0.5, 0.3, 2 * h - p]])
    m_a, m_b, dt, alpha = 2e-9, 3e-9, 1e-6, 0.1
    pair = ContactPair(a=1, b=0, slaves=[0], triangles=tri, offset=2 * h)
    d = _pair_arrays(xa, xb, m_a, m_b)
    d["v_a"][:] = [1.0, -0.5, 0.0]                 # tangential, tiny slip increment: stick
    pair.update(d["x_a"], d["x_b"])
    assert pair.side == 1.0
    _evaluate(pair, d, dt, 0)
    k = alpha / (dt ** 2 * (1 / m_a + 1 / m_b))    # m_b: smallest master mass of the candidates
    F = np.array([-k * dt * 1.0, k * dt * 0.5, k * p])
    assert pair.friction_dissipation == 0.0 and np.hypot(F[0], F[1]) < 0.2 * F[2]
    np.testing.assert_allclose(d["f_a"], F, rtol=1e-9)
    w = np.array([0.6, 0.25, 0.15])
    np.testing.assert_allclose(d["f_b"].reshape(3, 3), -w[:, None] * F[None, :], rtol=1e-9,
                               atol=1e-15 * k * p)
    assert pair.n_active == 1 and pair.max_penetration == pytest.approx(p, rel=1e-9)
    # beyond the triangle's edge by more than lateral_tol (= offset): no contact
    d2 = _pair_arrays(np.array([[-1.1 * 2 * h, 0.3, 2 * h - p]]), xb, m_a, m_b)
    pair2 = ContactPair(a=1, b=0, slaves=[0], triangles=tri, offset=2 * h)
    pair2.update(d2["x_a"], d2["x_b"])
    _evaluate(pair2, d2, dt, 0)
    assert pair2.n_active == 0 and not d2["f_a"].any()


def test_ply_pair_release_dissipates_the_spring_work():
    """A slave sticking on a triangle of a translating ply B (relative velocity v_rel) for
    two evaluations, then lifted off: D = 3 k_t δ², δ = |v_rel| Δt, as for a tool (the
    spring's work on the trapezoidal increments, ½(0 + k_t δ)δ + ½(k_t δ + 2k_t δ)δ +
    ½(2k_t δ + 0)δ; the stored 2 k_t δ² forgotten), k_t = α/(Δt² (1/m_a + 1/m_b))."""
    xb = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    tri = np.array([[0, 1, 2]])
    p, h = 1e-4, 0.65
    m_a, m_b, dt, alpha = 2e-9, 3e-9, 1e-6, 0.1
    d = _pair_arrays(np.array([[0.5, 0.3, 2 * h - p]]), xb, m_a, m_b)
    d["v_a"][:] = [1.0, -0.5, 0.0]
    d["v_b"].reshape(-1, 3)[:] = [0.2, 0.1, 0.0]
    pair = ContactPair(a=1, b=0, slaves=[0], triangles=tri, offset=2 * h)
    pair.update(d["x_a"], d["x_b"])
    for step in range(2):
        _evaluate(pair, d, dt, step)
    assert pair.n_active == 1 and pair.friction_dissipation == 0.0        # stick
    d["x_a"][2] = 2 * h + p                                              # lifted off
    _evaluate(pair, d, dt, 2)
    assert pair.n_active == 0
    kt = alpha / (dt ** 2 * (1 / m_a + 1 / m_b))
    delta = math.hypot(1.0 - 0.2, -0.5 - 0.1) * dt
    assert pair.friction_dissipation == pytest.approx(3 * kt * delta ** 2, rel=1e-12)
    _evaluate(pair, d, dt, 3)                                            # counted once
    assert pair.friction_dissipation == pytest.approx(3 * kt * delta ** 2, rel=1e-12)


@pytest.mark.parametrize("height", [0.3, -0.1])
def test_node_meeting_a_free_edge_conserves_energy(height):
    """Frictionless node sliding towards the free edge of a fixed ply B, at ``height``·offset
    above B's mid-surface (negative: below it, as a ply beside B's edge on the die): the
    rounded edge (radius offset) turns it back or over; kinetic + penalty energy stays at its
    initial value to O(Δt²), so no energy appears when the edge comes under the node (a
    contact that started only within offset/4 of the edge switched on at 0.6·offset deep).
    Below the mid-surface the edge pushes sideways only: z and |v| are kept."""
    h = 0.65
    offset = 2 * h
    xb, tb = grid_patch(6, 2.0, (6.0, 6.0), 0.0, 0.0)     # B over x, y in [0, 12]
    x0 = np.array([[-offset - 0.05, 6.3, height * offset]])
    m_a, m_b, dt, v0 = 2e-9, 1e-6, 1e-6, 2e4
    d = _pair_arrays(x0, xb, m_a, m_b)
    d["v_a"][:] = [v0, 0.0, 0.0]
    pair = ContactPair(a=1, b=0, slaves=[0], triangles=tb, offset=offset, mu=0.0,
                               side=1.0, skin=0.05)
    e0 = 0.5 * m_a * v0 ** 2
    worst, touched = 0.0, 0
    for step in range(600):
        d["f_a"][:] = 0.0
        d["f_b"][:] = 0.0
        _evaluate(pair, d, dt, step)
        touched += pair.n_active
        # energy at the step: the leapfrog's kinetic energy at the half steps averaged
        v_half = d["v_a"].copy()
        d["v_a"] += dt * d["f_a"] / d["mass_a"]
        k_avg = 0.25 * m_a * (v_half @ v_half + d["v_a"] @ d["v_a"])
        worst = max(worst, abs(k_avg + pair.stats[STAT_ENERGY] - e0))
        d["x_a"] += dt * d["v_a"]
    assert touched > 5, "the node must reach the edge"
    assert d["v_a"][0] < 0.0 or d["x_a"][0] > 0.0        # turned back, or over the edge
    # during the contact the leapfrog's energy wobbles by O((ωΔt)²) = O(α) (here ≈ 2 %);
    # once the node has left the edge, the kinetic energy is back at its initial value
    assert pair.n_active == 0
    assert worst < 0.05 * e0, worst / e0
    assert 0.5 * m_a * (d["v_a"] @ d["v_a"]) == pytest.approx(e0, rel=5e-3)
    if height < 0.0:
        assert d["x_a"][2] == pytest.approx(height * offset, abs=1e-12)
        assert d["v_a"][0] == pytest.approx(-v0, rel=1e-3)


def test_ply_pair_momentum_and_friction():
    """Patch A (free nodes) pressed onto a heavier patch B (free nodes) while sliding over it:
    the total momentum changes by the external impulse only, to round-off (action =
    reaction); the friction impulse opposes the sliding and is μ times the normal impulse
    while everything slides; the relative velocity drops."""
    rho, h, mu = 6.3e-10, 0.65, 0.2
    xb, tb = grid_patch(8, 1.0, (0.0, 0.0), 0.0, 0.0)
    xa, _ = grid_patch(5, 0.7, (0.0, 0.0), 17.0, 2 * h)
    m_a, m_b = rho * 0.49, 100 * rho * 1.0
    d = _pair_arrays(xa, xb, m_a, m_b)
    na, nb = xa.shape[0], xb.shape[0]
    v_rel0 = 50.0
    d["v_a"].reshape(-1, 3)[:] = [v_rel0, 0.0, 0.0]
    pair = ContactPair(a=1, b=0, slaves=np.arange(na), triangles=tb, offset=2 * h,
                               mu=mu, skin=0.01, damping_ratio=1.0)
    dt = 1e-6
    f_ext_a = np.zeros(3 * na)
    f_ext_a[2::3] = -2e-4 / na                     # press A onto B (N per node)
    mom = lambda: (d["mass_a"] * d["v_a"]).reshape(-1, 3).sum(0) + \
        (d["mass_b"] * d["v_b"]).reshape(-1, 3).sum(0)   # noqa: E731
    P0 = mom()
    ext_impulse = np.zeros(3)
    imp_a = np.zeros(3)
    scale = 0.0
    for step in range(600):
        d["f_a"][:] = 0.0
        d["f_b"][:] = 0.0
        d["p_a"][:] = 0.0
        pair.update(d["x_a"], d["x_b"])
        _evaluate(pair, d, dt, step)
        imp_a += dt * d["f_a"].reshape(-1, 3).sum(0)
        scale += dt * np.abs(d["f_a"]).sum()
        ext_impulse += dt * f_ext_a.reshape(-1, 3).sum(0)
        d["v_a"] += dt * (f_ext_a + d["f_a"]) / d["mass_a"]
        d["v_b"] += dt * d["f_b"] / d["mass_b"]
        d["x_a"] += dt * d["v_a"]
        d["x_b"] += dt * d["v_b"]
    assert pair.n_active == na
    dP = mom() - P0 - ext_impulse
    assert np.abs(dP).max() <= 1e-13 * scale
    # friction against the sliding, Coulomb while sliding
    assert imp_a[0] < 0 and imp_a[2] > 0
    assert -imp_a[0] / imp_a[2] == pytest.approx(mu, rel=1e-2)
    va = (d["mass_a"] * d["v_a"]).reshape(-1, 3).sum(0) / (m_a * na)
    vb = (d["mass_b"] * d["v_b"]).reshape(-1, 3).sum(0) / (m_b * nb)
    # Coulomb deceleration of the relative sliding: μ P T (1/M_A + 1/M_B)
    T = 600 * dt
    dv = mu * 2e-4 * T * (1 / (m_a * na) + 1 / (m_b * nb))
    assert v_rel0 - (va[0] - vb[0]) == pytest.approx(dv, rel=2e-2)
    assert pair.friction_dissipation > 0.0
    assert pair.max_penetration < 0.05 * 2 * h
    print(f"|dP|/impulse = {np.abs(dP).max() / scale:.2e}, friction/normal impulse = "
          f"{-imp_a[0] / imp_a[2]:.4f}, v_rel {v_rel0} -> {va[0] - vb[0]:.3f} mm/s "
          f"(Coulomb: {v_rel0 - dv:.3f}), "
          f"builds {pair.n_builds}, max pen {pair.max_penetration:.3e}")


def test_verlet_list_is_complete_and_rebuilt_only_beyond_skin():
    rng = np.random.default_rng(7)
    h = 0.65
    wave = lambda x, y: 0.3 * np.sin(0.5 * x) * np.cos(0.4 * y)     # noqa: E731
    xb, tb = grid_patch(12, 1.0, (0.0, 0.0), 0.0, wave)
    xa, _ = grid_patch(10, 0.8, (0.7, -0.4), 23.0, 0.0)
    xa[:, 2] = wave(xa[:, 0], xa[:, 1]) + 2 * h * rng.uniform(0.3, 1.8, xa.shape[0])
    skin = 0.2
    pair = ContactPair(a=1, b=0, slaves=np.arange(xa.shape[0]), triangles=tb,
                               offset=2 * h, skin=skin)
    x_a, x_b = xa.ravel().copy(), xb.ravel().copy()
    assert pair.needs_rebuild(x_a, x_b)
    assert pair.update(x_a, x_b) and pair.n_builds == 1

    def check_complete(exact=False):
        # pair.triangles: the pair's own (canonical, geometric) order of tb's rows
        dist = brute_distance(x_a.reshape(-1, 3), x_b.reshape(-1, 3)[pair.triangles])
        want = set(map(tuple, np.argwhere(dist <= pair.reach)))
        have = set(map(tuple, pair.pairs()))
        assert want and want <= have
        if exact:       # at a build: exactly the pairs within reach + 2 skin (borderline aside)
            inner = set(map(tuple, np.argwhere(dist <= pair.radius - 1e-9)))
            outer = set(map(tuple, np.argwhere(dist <= pair.radius + 1e-9)))
            assert pair.radius == pytest.approx(pair.reach + 2 * skin)
            assert inner <= have <= outer
        return len(want), len(have)

    n_want, n_have = check_complete(exact=True)
    # every node moves by 0.95 skin, A towards B and B towards A: no rebuild, still complete
    da = rng.normal(size=xa.shape)
    da[:, 2] = -np.abs(da[:, 2]) - 1.0
    db = rng.normal(size=xb.shape)
    db[:, 2] = np.abs(db[:, 2]) + 1.0
    x_a += (0.95 * skin * da / np.linalg.norm(da, axis=1)[:, None]).ravel()
    x_b += (0.95 * skin * db / np.linalg.norm(db, axis=1)[:, None]).ravel()
    assert not pair.needs_rebuild(x_a, x_b)
    assert not pair.update(x_a, x_b) and pair.n_builds == 1
    check_complete()
    # one node of B beyond the skin: rebuild
    x_b[3 * 40 + 2] += 0.1 * skin
    assert pair.needs_rebuild(x_a, x_b)
    assert pair.update(x_a, x_b) and pair.n_builds == 2
    check_complete(exact=True)
    print(f"brute-force pairs {n_want}, listed {n_have}")


@pytest.mark.parametrize("shape", ["dome", "fold", "far", "sparse"])
def test_grid_candidates_are_exactly_the_triangles_within_the_radius(shape):
    """grid_candidates (the pairs' Verlet-list search) against the brute-force distances of
    every slave to every triangle: the same (slave, triangle) pairs within r_list (a band of
    1e-9 aside), each slave's sorted by distance (equal distances by triangle number), and the
    distances those of the closest points. On a dome (a ply drawn 40 mm deep, slaves above
    and below it), a fold (a sheet bent back over itself: slaves between its two layers), a
    slave cloud far from every triangle (empty lists), and triangles spread over a large box
    with a few slaves, two of them metres away (the grid made coarse)."""
    from fenicsx_drape.physics.contact.ply_contact import grid_candidates
    rng = np.random.default_rng(11)
    if shape == "dome":
        xb, tb = grid_patch(16, 5.0, (0.0, 0.0), 30.0,
                            lambda x, y: -40.0 * np.exp(-(x * x + y * y) / 600.0))
        xa = xb[rng.choice(len(xb), 120, replace=False)] + rng.normal(0.0, 1.5, (120, 3))
    elif shape == "fold":
        xb, tb = grid_patch(12, 2.0, (0.0, 0.0))
        bent = xb[:, 0] > 0.0                       # the half x > 0 turned back over x < 0
        xb[bent, 2] = 3.0 + 0.2 * xb[bent, 0]
        xb[bent, 0] = -xb[bent, 0]
        xa = np.column_stack([rng.uniform(-12, 0, 80), rng.uniform(-12, 12, 80),
                              rng.uniform(-0.5, 3.5, 80)])
    elif shape == "far":
        xb, tb = grid_patch(8, 1.0, (0.0, 0.0))
        xa = rng.normal(0.0, 1.0, (30, 3)) + [0.0, 0.0, 50.0]
    else:                                           # four slaves near it, two 2 m away
        xb, tb = grid_patch(30, 10.0, (0.0, 0.0), 0.0, lambda x, y: 0.01 * x * y)
        xa = np.vstack([xb[[17, 301, 480, 777]] + rng.normal(0.0, 1.0, (4, 3)),
                        [[2000.0, -1500.0, 1800.0], [-2000.0, 1900.0, -1700.0]]])
    r_list = 2.5
    x_a, x_b = xa.ravel().copy(), xb.ravel().copy()
    slaves = np.arange(len(xa), dtype=np.int64)
    ptr = np.zeros(len(xa) + 1, dtype=np.int64)
    tri, dist = grid_candidates(slaves, tb, x_a, x_b, r_list, ptr)
    exact = brute_distance(xa, xb[tb])
    have = set()
    for s in range(len(xa)):
        run_t, run_d = tri[ptr[s]:ptr[s + 1]], dist[ptr[s]:ptr[s + 1]]
        assert np.all(np.diff(run_d) >= 0.0)
        ties = np.diff(run_d) == 0.0
        assert np.all(np.diff(run_t)[ties] > 0)
        assert np.allclose(run_d, exact[s, run_t], rtol=0.0, atol=1e-9)
        have |= {(s, int(t)) for t in run_t}
    inner = set(map(tuple, np.argwhere(exact <= r_list - 1e-9)))
    outer = set(map(tuple, np.argwhere(exact <= r_list + 1e-9)))
    assert inner <= have <= outer
    if shape == "far":
        assert not have
    else:
        assert len(inner) >= 4 * len(xa) // 3
    print(f"{shape}: {len(have)} pairs of {len(xa)} slaves and {len(tb)} triangles")


def test_one_ply_makes_no_pair_and_stacks_pair_neighbours():
    tri = np.array([[0, 1, 2]])
    assert neighbour_pairs([0.0], [1.3], [np.arange(3)], [tri]) == []
    pairs = neighbour_pairs([2.6, 0.0, 1.3], [1.3, 1.0, 1.2], [np.arange(3)] * 3,
                                    [tri] * 3)
    assert [(p.a, p.b) for p in pairs] == [(2, 1), (0, 2)]
    assert [p.offset for p in pairs] == pytest.approx([1.1, 1.25])
    assert all(p.mu == 0.2 for p in pairs)


def test_p2_cells_split_into_four_oriented_triangles():
    X = np.array([[0.0, 0.0], [3.0, 0.5], [0.5, 2.0]])
    mid = np.array([(X[1] + X[2]) / 2, (X[0] + X[2]) / 2, (X[0] + X[1]) / 2])
    pts = np.vstack([X, mid])
    sub = surface_triangles(np.arange(6)[None, :])
    def area(t):                      # signed area: z of the cross product of two edges
        (ax, ay), (bx, by) = pts[t[1]] - pts[t[0]], pts[t[2]] - pts[t[0]]
        return 0.5 * (ax * by - ay * bx)
    areas = np.array([area(t) for t in sub])
    assert sub.shape == (4, 3) and np.allclose(areas, area([0, 1, 2]) / 4)
    assert np.all(areas > 0)


@pytest.mark.parametrize("kink", [+1.0, -1.0])
def test_penalty_force_is_conservative_across_a_kink_of_the_master(kink):
    """A frictionless slave pressed into ply B is carried over a kink of B and back along the
    same path (B = z = kink·tanθ |x|: +1 a valley, concave as seen from the slave, −1 a
    ridge). The penalty force derives from ½ k p², p from the distance to the closest point
    of B's surface (a function of position only), so its work around the closed path is
    zero: here the trapezoidal sum, O(Δx²). Over a valley the slave projects inside both
    facets near the kink; keeping the facet it came from while it projects inside it (not
    the closer one) made p jump up at each change of facet: energy without work, which the
    4-ply hemisphere's stack showed as a friction tally above the tools' work."""
    theta = math.radians(10.0)
    offset = 2 * OFFSET
    xb, tb = grid_patch(4, 2.0, (0.0, 0.0), z=lambda x, y: kink * math.tan(theta) * np.abs(x))
    m_a, m_b, dt = 2e-9, 3e-9, 1e-6
    z0 = offset - 0.05 if kink > 0 else offset - 0.3
    # an even number of points: none on the kink line x = 0, where over the valley the slave
    # has two closest points (one on each facet, at the same distance) and the force's x
    # component is +F or −F by which one round-off picks; with a point there the trapezoid
    # takes ±F·Δx/2 of work, O(Δx) not O(Δx²), and the sum hangs on that tie-break
    path = np.concatenate([np.linspace(-1.5, 1.5, 1500), np.linspace(1.5, -1.5, 1500)[1:]])
    d = _pair_arrays(np.array([[path[0], 0.3, z0]]), xb, m_a, m_b)
    pair = ContactPair(a=1, b=0, slaves=[0], triangles=tb, offset=offset, mu=0.0, side=1.0)
    work, f_old, e = 0.0, None, []
    for step, x in enumerate(path):
        x_old = d["x_a"][0]
        d["x_a"][0] = x
        d["f_a"][:] = 0.0
        d["f_b"][:] = 0.0
        _evaluate(pair, d, dt, step)
        assert pair.n_active == 1
        f = d["f_a"].copy()
        if f_old is not None:
            work += 0.5 * (f_old[0] + f[0]) * (x - x_old)     # the path runs along x only
        f_old = f
        e.append(pair.stats[STAT_ENERGY])
    k = 0.1 * m_a * m_b / (m_a + m_b) / dt ** 2
    p_max = math.sqrt(2.0 * max(e) / k)
    # the closed path: the stored energy is back, the work is zero to the trapezoid's error
    assert e[-1] == pytest.approx(e[0], rel=1e-12)
    assert abs(work) < 1e-6 * k * p_max ** 2, work / (k * p_max ** 2)
