"""Implicit yarn tension (fenicsx_drape.solver.yarn_tension, docs/implicit-tension.md).

References, none of them the code under test: scipy.linalg.solve_banded and a NumPy
re-implementation of the sweep; the static elongation F L/(C w) of an end-loaded chain; the
weight below each segment of a vertical hanging chain; the discrete elastic catenary of a
pinned chain, solved here with scipy; the uniform strain N₀/C of a net under biaxial load; the
energy factor 1/(1 + h²ω²) per step of backward Euler on the net's string mode.
"""

import numpy as np
import pytest
from scipy.linalg import solve_banded
from scipy.optimize import fsolve

from fenicsx_drape.model.plies import aligned_lattice
from fenicsx_drape.model.yarn_lines import yarn_lines
from fenicsx_drape.physics.material import FabricLaw
from fenicsx_drape.solver.yarn_tension import (WARP, WEFT, ImplicitYarnTension, YarnChains,
                                               explicit_tension_time_step, thomas, yarn_chains)

RHO_A = 6.3e-10          # t/mm², G1151
G = 9810.0               # mm/s²
C_YARN = 1e4             # N/mm, the unscaled C11 of G1151
STEP_FACTOR = 50.0       # Δt / the explicit tension bound


def leapfrog_step(tension, x, v, mass, clamped, f_ext, dt, damping=0.0):
    """The damped leapfrog predictor without tension, then the implicit tension."""
    a, b = 1.0 - 0.5 * damping * dt, 1.0 / (1.0 + 0.5 * damping * dt)
    v[:] = np.where(clamped, 0.0, (a * v + dt * f_ext / mass) * b)
    x += dt * v
    return tension.project(x, v, mass, clamped, dt, dt, damping)


def chain(n_nodes, length, direction, width=5.0, C=C_YARN):
    """A straight chain of n_nodes along ``direction`` from the origin, its lumped masses."""
    e = np.asarray(direction, float) / np.linalg.norm(direction)
    X = np.linspace(0.0, length, n_nodes)[:, None] * e
    ch = YarnChains.from_lines(WARP, X, [np.arange(n_nodes)], width, C)
    s = length / (n_nodes - 1)
    m = np.full(n_nodes, RHO_A * width * s)
    m[[0, -1]] *= 0.5
    return X, ch, m


# --- the line solve --------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 2, 7, 60])
def test_thomas_equals_solve_banded(n):
    rng = np.random.default_rng(n)
    lower, upper = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    diag = 2.5 + rng.uniform(0, 1, n)
    rhs = rng.normal(size=n)
    out, work = np.zeros(n), np.zeros(n)
    thomas(lower, diag, upper, rhs, n, work, out)
    ab = np.zeros((3, n))
    ab[0, 1:], ab[1], ab[2, :-1] = upper[:-1], diag, lower[1:]
    ref = solve_banded((1, 1), ab, rhs)
    assert np.max(np.abs(out - ref)) <= 1e-12 * np.max(np.abs(ref))


def reference_sweeps(chains, X, x_star, mass, clamped, h2, n_sweeps):
    """The sweeps of the module docstring in NumPy (per-node 3 × 3 inverses with
    numpy.linalg.inv, per-line banded solves with scipy), from λ = 0."""
    x = x_star.reshape(-1, 3).copy()
    xs = x_star.reshape(-1, 3)
    m = mass.reshape(-1, 3)
    cl = clamped.reshape(-1, 3)
    lam = [np.zeros(c.n_segments) for c in chains]
    ends = [c.segment_ends() for c in chains]
    for _ in range(n_sweeps):
        for f, c in enumerate(chains):
            q = np.zeros_like(x)
            Gm = np.zeros((len(x), 3, 3))
            for (a, b), lm in zip(ends, lam):
                d = x[b] - x[a]
                L = np.linalg.norm(d, axis=1)
                nn = d / L[:, None]
                np.add.at(q, a, -(lm / L)[:, None] * d)
                np.add.at(q, b, (lm / L)[:, None] * d)
                P = np.eye(3) - nn[:, :, None] * nn[:, None, :]
                gb = (2.0 * np.abs(lm) / L)[:, None, None] * P
                np.add.at(Gm, a, gb)
                np.add.at(Gm, b, gb)
            Mt = Gm + m[:, :, None] * np.eye(3)
            W = np.zeros_like(Mt)
            for i in range(len(x)):
                free = ~cl[i]
                if free.any():
                    W[i][np.ix_(free, free)] = np.linalg.inv(Mt[i][np.ix_(free, free)])
            g = np.where(cl, 0.0, m * (x - xs) + q)
            u = np.einsum("nij,nj->ni", W, g)
            a, b = ends[f]
            d = x[b] - x[a]
            L = np.linalg.norm(d, axis=1)
            nn = d / L[:, None]
            C = L - c.rest_length
            kap = np.where(C >= 0, 1.0, c.compression_factor) * c.stiffness * h2
            p = np.zeros_like(x)
            s0 = 0
            for k in range(c.n_lines):
                mseg = c.offsets[k + 1] - c.offsets[k] - 1
                sl = slice(s0, s0 + mseg)
                na, nb, ka = nn[sl], b[sl], kap[sl]
                wa, wb = W[a[sl]], W[nb]
                diag = 1 + ka * (np.einsum("ni,nij,nj->n", na, wa, na)
                                 + np.einsum("ni,nij,nj->n", na, wb, na))
                off = np.einsum("ni,nij,nj->n", na[:-1], wb[:-1], na[1:])
                ab = np.zeros((3, mseg))
                ab[1] = diag
                ab[0, 1:] = -ka[:-1] * off
                ab[2, :-1] = -ka[1:] * off
                Ju = np.einsum("ni,ni->n", na, u[b[sl]] - u[a[sl]])
                rhs = ka * (C[sl] - Ju) - lam[f][sl]
                dl = solve_banded((1, 1), ab, rhs)
                lam[f][sl] += dl
                np.add.at(p, a[sl], -dl[:, None] * na)
                np.add.at(p, nb, dl[:, None] * na)
                s0 += mseg
            x = x - u - np.einsum("nij,nj->ni", W, p)
    return x.ravel(), lam


def test_sweeps_equal_numpy_reference():
    """Three warp/weft sweeps of the numba kernels equal the NumPy/scipy ones to 1e-12 on a
    stretched, crumpled 20° lattice with a clamped edge and a soft compression."""
    points, cells = aligned_lattice((30.0, 20.0), (0.0, 0.0), 20.0, 5.0)
    warp, weft = yarn_lines(points, cells, 20.0)
    law = FabricLaw(C11=C_YARN, C22=0.5 * C_YARN, compression_factor=0.1)
    chains = yarn_chains(points, cells, warp, weft, law)
    n = len(points)
    rng = np.random.default_rng(3)
    X = np.zeros((n, 3))
    X[:, :2] = points
    x_star = (X * 1.001 + rng.normal(scale=0.02, size=X.shape)).ravel()
    mass = np.full(3 * n, RHO_A * 25.0)
    clamped = np.zeros(3 * n, dtype=bool)
    edge = np.flatnonzero(points[:, 0] < points[:, 0].min() + 1e-9)
    clamped[(3 * edge[:, None] + np.arange(3)).ravel()] = True
    clamped[3 * edge[0] + 2] = False                    # a node held in x and y only
    h2 = (STEP_FACTOR * explicit_tension_time_step(chains, mass[::3])) ** 2
    ref_x, ref_lam = reference_sweeps(chains, X, x_star, mass, clamped, h2, 3)
    tension = ImplicitYarnTension(chains, n, tol=0.0, max_sweeps=3, warm_start=False)
    x, v = x_star.copy(), np.zeros(3 * n)
    tension.project(x, v, mass, clamped, np.sqrt(h2))
    scale = np.max(np.abs(ref_x - x_star))
    assert np.max(np.abs(x - ref_x)) <= 1e-12 * scale
    for lam, ref in zip(tension.lam, ref_lam):
        assert np.max(np.abs(lam - ref)) <= 1e-12 * np.max(np.abs(ref))


# --- statics ---------------------------------------------------------------------------------

def test_end_loaded_chain_static_elongation():
    """A chain clamped at one end, F on the other, along an oblique direction: damped steps at
    50× the explicit tension bound reach ΔL = F L/(C w) and N = F/w in every segment."""
    L, w, F = 100.0, 5.0, 10.0
    X, ch, m = chain(21, L, (1.0, 2.0, 0.5), w)
    e = X[-1] / L
    n = len(X)
    mass, clamped = np.repeat(m, 3), np.zeros(3 * n, dtype=bool)
    clamped[:3] = True
    f_ext = np.zeros(3 * n)
    f_ext[-3:] = F * e
    dt = STEP_FACTOR * explicit_tension_time_step([ch], m)
    tension = ImplicitYarnTension([ch], n, tol=1e-13)
    x, v = X.ravel().copy(), np.zeros(3 * n)
    for _ in range(200):
        assert leapfrog_step(tension, x, v, mass, clamped, f_ext, dt, damping=0.2 / dt).converged
    end = x[-3:]
    assert np.linalg.norm(end) - L == pytest.approx(F * L / (C_YARN * w), rel=1e-9)
    assert np.linalg.norm(np.cross(end, e)) <= 1e-12 * L
    np.testing.assert_allclose(tension.tension(WARP), F / w, rtol=1e-9)


def test_vertical_hanging_chain():
    """A chain hanging from its top node under gravity: segment j carries the weight below it,
    T_j = g Σ_{i>j} m_i, and stretches by T_j/k_j (the exact static result of the chain)."""
    L, w, C = 200.0, 5.0, 1e-2          # a soft yarn, so the stretch is well above round-off
    X, ch, m = chain(41, L, (0.0, 0.0, -1.0), w, C)
    n = len(X)
    mass, clamped = np.repeat(m, 3), np.zeros(3 * n, dtype=bool)
    clamped[:3] = True
    f_ext = np.zeros(3 * n)
    f_ext[2::3] = -G * m
    dt = STEP_FACTOR * explicit_tension_time_step([ch], m)
    tension = ImplicitYarnTension([ch], n, tol=1e-13)
    x, v = X.ravel().copy(), np.zeros(3 * n)
    for _ in range(300):
        leapfrog_step(tension, x, v, mass, clamped, f_ext, dt, damping=0.2 / dt)
    T = G * np.cumsum(m[::-1])[::-1][1:]
    np.testing.assert_allclose(tension.tension(WARP) * w, T, rtol=1e-9)
    z_ref = -np.concatenate([[0.0], np.cumsum(ch.rest_length + T / ch.stiffness)])
    np.testing.assert_allclose(x[2::3], z_ref, rtol=0, atol=1e-9 * np.sum(T / ch.stiffness))


def discrete_elastic_catenary(ell, k, m, span):
    """The pinned chain's equilibrium (node 0 at the origin, node N at (span, 0), interior
    masses m[1:-1] under gravity −z): segment j carries the tension vector
    t_j = (H, V₀ + g Σ_{i=1}^{j} m_i) and is t_j/|t_j| (ℓ_j + |t_j|/k_j) long; H and V₀ close
    the chain on the far support."""
    wsum = np.concatenate([[0.0], np.cumsum(G * m[1:-1])])

    def segments(p):
        t = np.stack([np.full(len(ell), p[0]), p[1] + wsum], axis=1)
        T = np.linalg.norm(t, axis=1)
        return t / T[:, None] * (ell + T / k)[:, None], T

    def closure(p):
        d, _ = segments(p)
        return d.sum(axis=0) - np.array([span, 0.0])

    weight = wsum[-1]
    p = fsolve(closure, [weight, -0.5 * weight], xtol=1e-13)
    assert np.max(np.abs(closure(p))) <= 1e-12 * span
    d, T = segments(p)
    return np.concatenate([[[0.0, 0.0]], np.cumsum(d, axis=0)]), T


def test_pinned_chain_discrete_elastic_catenary():
    """The discrete elastic catenary (solved above with scipy) is a fixed point of the scheme
    at 50× the explicit bound: started there at rest, the chain stays to 1e-9 of its sag and
    its recovered tension is the catenary's."""
    L, w, C, span = 100.0, 5.0, 50.0, 80.0
    X, ch, m = chain(21, L, (1.0, 0.0, 0.0), w, C)
    n = len(X)
    xz, T = discrete_elastic_catenary(ch.rest_length, ch.stiffness, m, span)
    stretch = T / (ch.stiffness * ch.rest_length)
    assert stretch.max() > 1e-6                         # the elastic part is well above 1e-9
    mass, clamped = np.repeat(m, 3), np.zeros(3 * n, dtype=bool)
    clamped[:3] = clamped[-3:] = True
    f_ext = np.zeros(3 * n)
    f_ext[2::3] = -G * m
    x = np.zeros((n, 3))
    x[:, 0], x[:, 2] = xz[:, 0], xz[:, 1]
    x0 = x.ravel().copy()
    x, v = x0.copy(), np.zeros(3 * n)
    dt = STEP_FACTOR * explicit_tension_time_step([ch], m)
    tension = ImplicitYarnTension([ch], n, tol=1e-13, max_sweeps=200)
    for _ in range(20):
        assert leapfrog_step(tension, x, v, mass, clamped, f_ext, dt).converged
    sag = -xz[:, 1].min()
    assert np.max(np.abs(x - x0)) <= 1e-9 * sag
    np.testing.assert_allclose(tension.tension(WARP) * w, T, rtol=1e-7)


def lattice_net(size, spacing, law):
    points, cells = aligned_lattice(size, (0.0, 0.0), 0.0, spacing)
    warp, weft = yarn_lines(points, cells, 0.0)
    chains = yarn_chains(points, cells, warp, weft, law)
    n = len(points)
    X = np.zeros((n, 3))
    X[:, :2] = points
    m = RHO_A * spacing ** 2 * np.ones(n)
    return X, chains, m


def test_net_under_biaxial_load():
    """A free 0/90 net pulled at every yarn end by N₀ w (its line's width): every warp segment
    reaches ε = N₀/C11, every weft segment N₀/C22, N = N₀, and the net is stretched uniformly
    about its centre."""
    law = FabricLaw(C11=C_YARN, C22=0.5 * C_YARN)
    s, N0 = 5.0, 2.0
    X, chains, m = lattice_net((40.0, 30.0), s, law)
    n = len(X)
    # a free net's lumped masses: quarter cells at the corners, half cells on the edges
    on_x = np.isclose(X[:, 0], 0) | np.isclose(X[:, 0], 40.0)
    on_y = np.isclose(X[:, 1], 0) | np.isclose(X[:, 1], 30.0)
    m = m * np.where(on_x, 0.5, 1.0) * np.where(on_y, 0.5, 1.0)
    mass, clamped = np.repeat(m, 3), np.zeros(3 * n, dtype=bool)
    f_ext = np.zeros((n, 3))
    for ch in chains:
        for k in range(ch.n_lines):
            first, last = ch.offsets[k], ch.offsets[k + 1] - 1
            s_first, s_last = first - k, last - k - 1
            d = X[ch.nodes[last]] - X[ch.nodes[first]]
            e = d / np.linalg.norm(d)
            f_ext[ch.nodes[first]] -= N0 * ch.width[s_first] * e
            f_ext[ch.nodes[last]] += N0 * ch.width[s_last] * e
    dt = STEP_FACTOR * explicit_tension_time_step(chains, m)
    tension = ImplicitYarnTension(chains, n, tol=1e-13)
    x, v = X.ravel().copy(), np.zeros(3 * n)
    for _ in range(200):
        leapfrog_step(tension, x, v, mass, clamped, f_ext.ravel(), dt, damping=0.2 / dt)
    for family in (WARP, WEFT):
        np.testing.assert_allclose(tension.tension(family), N0, rtol=1e-9)
    centre = X.mean(axis=0)
    strain = np.array([N0 / law.C11, N0 / law.C22, 0.0])
    x_ref = centre + (X - centre) * (1.0 + strain)
    np.testing.assert_allclose(x.reshape(-1, 3), x_ref, rtol=0, atol=1e-9 * strain[0] * 40.0)


# --- dynamics --------------------------------------------------------------------------------

def stretched_net(n_cells, s, eps0):
    """A square 0/90 net of n_cells², its edge nodes clamped at the uniformly pre-stretched
    positions (1 + ε₀)X."""
    law = FabricLaw(C11=C_YARN, C22=C_YARN)
    L = n_cells * s
    X, chains, m = lattice_net((L, L), s, law)
    edge = (np.isclose(X[:, 0], 0) | np.isclose(X[:, 0], L) | np.isclose(X[:, 1], 0)
            | np.isclose(X[:, 1], L))
    clamped = np.repeat(edge, 3)
    return X, chains, m, clamped, (1.0 + eps0) * X.ravel()


def test_string_mode_of_stretched_net_decays_as_backward_euler():
    """A pre-stretched net (ε₀ = 1e-4, clamped edges) set moving in its first transverse mode
    z ∝ sin(πi/n) sin(πj/n), undamped, at 50× the explicit tension bound: stable, and its
    energy K + U_T − U_T(rest) falls by the backward-Euler factor 1/(1 + h²ω²) each step,
    ω² = 8 T₀ sin²(π/2n) / (m ℓ) the mode's frequency (T₀ = k ε₀ s, ℓ = (1 + ε₀) s)."""
    n_cells, s, eps0 = 8, 5.0, 1e-4
    X, chains, m, clamped, x0 = stretched_net(n_cells, s, eps0)
    n = len(X)
    mass = np.repeat(m, 3)
    dt = STEP_FACTOR * explicit_tension_time_step(chains, m)
    k = C_YARN * s / s                                   # C w / ℓ, interior lines: w = ℓ = s
    omega2 = 8.0 * k * eps0 * s * np.sin(np.pi / (2 * n_cells)) ** 2 / (m[0] * (1 + eps0) * s)
    tension = ImplicitYarnTension(chains, n, tol=1e-14, max_sweeps=200)
    U_rest = tension.energy(x0)
    i, j = np.rint(X[:, 0] / s), np.rint(X[:, 1] / s)
    shape = np.sin(np.pi * i / n_cells) * np.sin(np.pi * j / n_cells)
    amplitude = 1e-4 * s
    x, v = x0.copy(), np.zeros(3 * n)
    v[2::3] = amplitude * np.sqrt(omega2) * shape
    f_ext = np.zeros(3 * n)

    def energy():
        return 0.5 * np.sum(mass * v * v) + tension.energy(x) - U_rest

    E = [energy()]
    for _ in range(40):
        assert leapfrog_step(tension, x, v, mass, clamped, f_ext, dt).converged
        E.append(energy())
    E = np.array(E)
    factor = 1.0 / (1.0 + dt * dt * omega2)
    # backward Euler for the mode: E_{n+1} = E_n/(1 + h²ω²) (from the first step on: the
    # initial velocity is not the scheme's v_0 = (x_0 − x_{−1})/h of the same motion)
    expected = E[1] * factor ** np.arange(len(E) - 1)
    # rtol: the mode's nonlinearity, (amplitude/ℓ)²/ε₀ = 1e-4
    np.testing.assert_allclose(E[1:], expected, rtol=1e-4)
    assert np.all(np.diff(E) <= 1e-12 * E[0])           # never a gain: stable
    assert dt * np.sqrt(omega2) > 0.1                     # the mode is not trivially resolved


def test_sweeps_converge_on_a_crumpled_net():
    """Warp↔weft sweeps on a pre-stretched net given a random 3-D kick, at 50× the explicit
    bound: the residual (strain) falls at every sweep and reaches 1e-12."""
    X, chains, m, clamped, x0 = stretched_net(8, 5.0, 1e-3)
    n = len(X)
    mass = np.repeat(m, 3)
    dt = STEP_FACTOR * explicit_tension_time_step(chains, m)
    rng = np.random.default_rng(7)
    v = np.where(clamped, 0.0, rng.normal(scale=1e-3 * 5.0 / dt, size=3 * n))
    x = x0 + dt * v
    tension = ImplicitYarnTension(chains, n, tol=1e-12, max_sweeps=200, warm_start=False)
    solve = tension.project(x, v, mass, clamped, dt)
    assert solve.converged
    h = np.array(solve.history)
    assert np.all(np.diff(h) < 0.0)


def test_sweeps_converge_on_a_compressed_net():
    """A net compressed by ε₀ = −1e-3 (clamped edges) given a random 3-D kick, at 150× the
    explicit bound ((hω)² ≈ 4 · 150² · 1e-3 = 90 for the compressed yarns' geometric
    stiffness): the sweeps still reach a residual of 1e-10 (with the compressed segments left
    out of the geometric bound of M̃ they diverge here)."""
    X, chains, m, clamped, x0 = stretched_net(8, 5.0, -1e-3)
    n = len(X)
    mass = np.repeat(m, 3)
    dt = 150.0 * explicit_tension_time_step(chains, m)
    rng = np.random.default_rng(7)
    v = np.where(clamped, 0.0, rng.normal(scale=1e-3 * 5.0 / dt, size=3 * n))
    x = x0 + dt * v
    tension = ImplicitYarnTension(chains, n, tol=1e-10, max_sweeps=500, warm_start=False)
    solve = tension.project(x, v, mass, clamped, dt)
    assert solve.converged
    assert np.all(np.isfinite(x))
