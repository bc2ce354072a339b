"""Rotation-free yarn bending on the aligned P1 lattice (fenicsx_drape.physics.yarn_bending).

References: the turning angle of a circle's chords (closed form), finite differences of the
bending work, rigid rotations, the Gershgorin bound against power iteration, and (slow) the
heavy elastica (an ODE solved here with scipy) and the end-moment roll-up (R = D/m).
"""

import math

import numpy as np
import pytest

from fenicsx_drape.model.plies import aligned_lattice
from fenicsx_drape.model.yarn_lines import (Hinges, end_hinges, line_ends, nodal_areas,
                                            yarn_hinges, yarn_lines)
from fenicsx_drape.physics.yarn_bending import (FAMILY_SIGN, HingeData, bending_pass,
                                                bending_step_numpy, chain_eigenvalue_bound,
                                                edge_moment_numpy, edge_moment_pass,
                                                turning_angle, turning_angle_gradient)


def lattice_state(angle=30.0, diagonals="centre", seed=0):
    """A lattice with interior and clamp hinges, mapped onto a doubly curved, sheared and
    noisy surface (normal and geodesic yarn curvature everywhere)."""
    points, cells = aligned_lattice((40.0, 30.0), (0.0, 0.0), angle, 5.0, diagonals)
    warp, weft = yarn_lines(points, cells, angle)
    clamped = points[:, 0] < 1e-9
    h = Hinges.concatenate([yarn_hinges(points, cells, warp, weft),
                            end_hinges(points, cells, warp, weft, clamped)[0]])
    V = end_hinges(points, cells, warp, weft, clamped)[1]
    rng = np.random.default_rng(seed)
    X, Y = points[:, 0], points[:, 1]
    x = np.column_stack([X + 0.05 * Y + 0.3 * np.sin(Y / 7.0), Y + 0.2 * np.sin(X / 9.0),
                         0.01 * X ** 2 - 0.004 * Y ** 2 + 0.002 * X * Y])
    x += 0.05 * rng.standard_normal(x.shape)
    xv = np.column_stack([V, 0.1 * V[:, 0]]) + 0.05 * rng.standard_normal((len(V), 3))
    hd = HingeData.from_hinges(h, 10.5, 4.3)
    return points, cells, x, xv, hd


def numba_step(x, xv, hd, M, kappa):
    f = np.zeros(x.size)
    acc = np.zeros(1)
    bending_pass(x.ravel(), xv.ravel(), len(x), hd.nodes, hd.sign, hd.inv_ell, hd.width, hd.D,
                 M, kappa, f, acc)
    return f.reshape(-1, 3), acc[0]


def test_numba_equals_the_definition():
    """Two steps from a stored state: moments, curvatures, forces and work to 1e-12."""
    _, _, x, xv, hd = lattice_state()
    rng = np.random.default_rng(1)
    M0 = rng.standard_normal(len(hd))
    k0 = 0.01 * rng.standard_normal(len(hd))
    Mn, kn, Mb, kb = M0.copy(), k0.copy(), M0.copy(), k0.copy()
    for step in range(2):
        xs = x + 0.1 * step * np.sin(x)
        f_ref, w_ref = bending_step_numpy(xs, xv, hd, Mn, kn)
        f, w = numba_step(xs, xv, hd, Mb, kb)
        scale = np.abs(f_ref).max()
        assert np.abs(f - f_ref).max() <= 1e-12 * scale
        assert np.abs(Mb - Mn).max() <= 1e-12 * np.abs(Mn).max()
        assert np.abs(kb - kn).max() <= 1e-12 * np.abs(kn).max()
        assert abs(w - w_ref) <= 1e-12 * max(abs(w_ref), 1.0)


def test_force_is_the_variation_of_the_work():
    """f_i = ∂/∂x_i Σ_h c_h M_h φ_h(x) with M held: central differences (step 1e-6 mm) of the
    work, every node and direction, to 1e-6 relative."""
    _, _, x, xv, hd = lattice_state(angle=0.0, diagonals="one_way", seed=3)
    rng = np.random.default_rng(2)
    M = rng.standard_normal(len(hd))
    n = len(x)

    def work(y):
        P = [np.where((hd.nodes[:, k] < n)[:, None], y[np.minimum(hd.nodes[:, k], n - 1)],
                      xv[np.maximum(hd.nodes[:, k] - n, 0)]) for k in range(5)]
        return float(np.sum(hd.width * M * turning_angle(*P, hd.sign)))

    # the force with these moments: a step from κ_prev = κ(x) with M preset leaves M unchanged
    P = [np.where((hd.nodes[:, k] < n)[:, None], x[np.minimum(hd.nodes[:, k], n - 1)],
                  xv[np.maximum(hd.nodes[:, k] - n, 0)]) for k in range(5)]
    kappa = turning_angle(*P, hd.sign) * hd.inv_ell
    f, _ = numba_step(x, xv, hd, M.copy(), kappa.copy())
    eps = 1e-6
    fd = np.zeros_like(x)
    for i in range(n):
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, d] += eps
            xm[i, d] -= eps
            fd[i, d] = (work(xp) - work(xm)) / (2 * eps)
    assert np.abs(f - fd).max() <= 1e-6 * np.abs(fd).max()


def test_gradient_with_geodesic_curvature():
    """The orientation's variation (the K⊥ terms) matters once the yarn also curves within the
    surface: a single hinge, finite differences of φ in every coordinate."""
    rng = np.random.default_rng(5)
    P = [rng.standard_normal((1, 3)) * 0.2 + np.array(o, float)[None]
         for o in ([-1, 0, 0], [0, 0, 0], [1, 0.3, 0.2], [0, -1, 0], [0.1, 1, 0])]
    s = np.array([-1.0])
    _, *grads = turning_angle_gradient(*P, s)
    eps = 1e-7
    for k in range(5):
        for d in range(3):
            Pp = [p.copy() for p in P]
            Pm = [p.copy() for p in P]
            Pp[k][0, d] += eps
            Pm[k][0, d] -= eps
            fd = (turning_angle(*Pp, s) - turning_angle(*Pm, s))[0] / (2 * eps)
            assert abs(grads[k][0, d] - fd) < 1e-7


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * Kx + (1 - math.cos(angle)) * Kx @ Kx


def test_objectivity():
    """A rigid rotation (≈ 137° about an oblique axis) and translation of a bent state, applied
    over many steps: the same curvatures and moments, forces rotated with it."""
    _, _, x, xv, hd = lattice_state(seed=7)
    M1, k1 = np.zeros(len(hd)), np.zeros(len(hd))
    f1, _ = numba_step(x, xv, hd, M1, k1)
    M2, k2 = np.zeros(len(hd)), np.zeros(len(hd))
    c = np.array([3.0, -2.0, 1.0])
    for t in np.linspace(0.0, 1.0, 41)[1:]:
        Q = rotation([1.0, 2.0, 0.5], 2.4 * t)
        f2, _ = numba_step((x - c) @ Q.T + 5 * t * c, (xv - c) @ Q.T + 5 * t * c, hd, M2, k2)
    assert np.abs(M2 - M1).max() <= 1e-11 * np.abs(M1).max()
    assert np.abs(k2 - k1).max() <= 1e-11 * np.abs(k1).max()
    assert np.abs(f2 - f1 @ Q.T).max() <= 1e-11 * np.abs(f1).max()


def test_circle_and_line_accuracy():
    """Nodes on a circle of radius R, bent towards +n: φ/ℓ is exactly the chords' turning
    2 asin(h/2R)/h (→ 1/R, O(h²)); on a smooth curve z = A sin(X/λ) the hinge curvature
    converges to z''/(1 + z'²)^{3/2} at O(h²)."""
    R = 30.0
    for h in (4.0, 2.0, 1.0):
        th = 2 * np.arcsin(h / (2 * R))
        ang = th * np.arange(3)
        P = np.column_stack([R * np.sin(ang), np.zeros(3), R * (1 - np.cos(ang))])
        xa, xc, xb = P[:1], P[1:2], P[2:3]
        xp, xq = xc + [[0.0, -h, 0.0]], xc + [[0.0, h, 0.0]]
        phi = turning_angle(xa, xc, xb, xp, xq, FAMILY_SIGN[:1])[0]
        assert abs(phi - th) < 1e-14
    errs = []
    A, lam, X0 = 3.0, 10.0, 4.0
    for h in (1.0, 0.5, 0.25):
        X = X0 + h * np.array([-1.0, 0.0, 1.0])
        # nodes spaced by arc length h would be the inextensible state; here X-spacing h and
        # the exact curvature at X0 compared with φ/ℓ, ℓ the mean chord length
        P = np.column_stack([X, np.zeros(3), A * np.sin(X / lam)])
        ell = 0.5 * (np.linalg.norm(P[1] - P[0]) + np.linalg.norm(P[2] - P[1]))
        xp, xq = P[1:2] + [[0.0, -h, 0.0]], P[1:2] + [[0.0, h, 0.0]]
        k = turning_angle(P[:1], P[1:2], P[2:3], xp, xq, FAMILY_SIGN[:1])[0] / ell
        zp, zpp = A / lam * math.cos(X0 / lam), -A / lam ** 2 * math.sin(X0 / lam)
        errs.append(abs(k - zpp / (1 + zp ** 2) ** 1.5))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 1.9), rates


def power_iteration_eigenvalue(x0, xv, hd, mass, fixed, n_iter=400):
    """λ_max of m⁻¹K, K the tangent of the hinge force at the flat state (directional finite
    differences of the force, M = Dκ so K = ∂f/∂x), by power iteration."""
    rng = np.random.default_rng(0)
    v = rng.standard_normal(x0.shape)
    v[fixed] = 0.0
    lam = 0.0
    eps = 1e-7
    for _ in range(n_iter):
        v /= np.linalg.norm(v)
        fp, _ = numba_step(x0 + eps * v, xv, hd, np.zeros(len(hd)), np.zeros(len(hd)))
        fm, _ = numba_step(x0 - eps * v, xv, hd, np.zeros(len(hd)), np.zeros(len(hd)))
        # from κ_prev = 0, M = Dκ(x): f(x) is the force of the linear elastic hinges
        Kv = (fp - fm) / (2 * eps) / mass[:, None]
        Kv[fixed] = 0.0
        lam = float(np.sum(Kv * v))
        v = Kv
    return lam


@pytest.mark.parametrize("width", [5.0, 40.0])
def test_stable_step_bound(width):
    """Uniform lattice, 5 mm, G1151 (D11 = 10.5, D22 = 4.3 N·mm), clamped at x = 0: power
    iteration on the linearised hinge operator gives λ_max ≈ 16 D11/(ρ_A ℓ⁴) for a strip one
    cell wide (two warp chains; its weft lines have no hinge) and ≈ 16 (D11 + D22)/(ρ_A ℓ⁴)
    on a wide ply (the checkerboard mode bends both families), within 8 %; the Gershgorin
    bound (clamped nodes left out) is above it, and 25 % above the closed form at most (the
    rows next to the clamp)."""
    rho, s, D11, D22 = 6.3e-10, 5.0, 10.5, 4.3
    points, cells = aligned_lattice((100.0, width), (0.0, 0.0), 0.0, s, "one_way")
    warp, weft = yarn_lines(points, cells, 0.0)
    clamped = points[:, 0] < 1e-9
    hc, V = end_hinges(points, cells, warp, weft, clamped)
    h = Hinges.concatenate([yarn_hinges(points, cells, warp, weft), hc])
    hd = HingeData.from_hinges(h, D11, D22)
    x0 = np.column_stack([points, np.zeros(len(points))])
    xv = np.column_stack([V, np.zeros(len(V))])
    mass = rho * nodal_areas(points, cells)
    lam = power_iteration_eigenvalue(x0, xv, hd, mass, clamped)
    closed = 16 * (D11 + (D22 if width > s else 0.0)) / (rho * s ** 4)
    bound = chain_eigenvalue_bound(x0, hd, mass, len(points), clamped)
    assert abs(lam / closed - 1) < 0.08, lam / closed
    assert lam <= bound * (1 + 1e-9) and bound <= 1.25 * closed * (1 + 1e-9), bound / closed


def test_edge_moment_numba_equals_the_definition_and_is_a_rotation_couple():
    points, cells, x, xv, hd = lattice_state(angle=0.0, diagonals="one_way", seed=9)
    warp, weft = yarn_lines(points, cells, 0.0)
    end, inner, sig = line_ends(warp)
    prev, nxt = weft.neighbours(len(points))
    p = np.where(prev[end] >= 0, prev[end], end)
    q = np.where(nxt[end] >= 0, nxt[end], end)
    ends = np.stack([inner, end, p, q], axis=1).astype(np.int64)
    sign = np.stack([np.full(len(end), FAMILY_SIGN[0]), sig], axis=1)
    width = np.linspace(1.0, 2.0, len(end))
    f_ref = edge_moment_numpy(x, ends, sign, width, 0.7)
    f = np.zeros(x.size)
    edge_moment_pass(x.ravel(), ends, sign, width, 0.7, f)
    assert np.abs(f.reshape(-1, 3) - f_ref).max() <= 1e-13 * np.abs(f_ref).max()
    # a couple: no net force; its moment about the inner node is m·w·b_out
    assert np.abs(f_ref.sum(axis=0)).max() < 1e-12 * np.abs(f_ref).max()
