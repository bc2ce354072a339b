"""Rotation-free yarn bending on the aligned P1 lattice (fenicsx_drape.physics.yarn_bending).

References: the turning angle of a circle's chords (closed form), finite differences of the
bending work, rigid rotations, the Gershgorin bound against power iteration, and (slow) the
heavy elastica (an ODE solved here with scipy) and the end-moment roll-up (R = D/m).
"""

import math

import numpy as np
import pytest

from fenicsx_drape.model.plies import aligned_lattice
from fenicsx_drape.model.yarn_lines import (Hinges, end_hinges, line_ends, mesh_edges,
                                            nodal_areas, yarn_hinges, yarn_lines)
from fenicsx_drape.physics.yarn_bending import (FAMILY_SIGN, HB_ROWS, HINGE_BLOCK, HingeData,
                                                bending_pass, bending_step_numpy,
                                                chain_eigenvalue_bound, edge_moment_numpy,
                                                edge_moment_pass, hinge_block, support_hinges,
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


def numba_step(x, xv, hd, M, kappa, with_support=False):
    """The numba pass: (f, work) or, ``with_support``, (f, work, the clamp hinges' share)."""
    f = np.zeros(x.size)
    fh = np.zeros(xv.size)
    fs, fsh = np.zeros(x.size), np.zeros(xv.size)
    acc = np.zeros(1)
    support = support_hinges(hd.nodes, len(x), len(xv))
    bending_pass(x.ravel(), xv.ravel(), len(x), hd.nodes, hd.sign, hd.inv_ell, hd.width, hd.D,
                 M, kappa, f, fh, acc, support, fs, fsh, hinge_block())
    if with_support:
        return f.reshape(-1, 3), acc[0], fs.reshape(-1, 3)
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


def test_support_share_is_the_clamp_hinges_force():
    """The share of the force the pass sets apart for the slope clamps is the definition's
    force of the hinges with a virtual node alone (to 1e-12), and the rest is that of the
    other hinges: the two partition the force."""
    _, _, x, xv, hd = lattice_state()
    rng = np.random.default_rng(4)
    M0 = rng.standard_normal(len(hd))
    k0 = 0.01 * rng.standard_normal(len(hd))
    support = support_hinges(hd.nodes, len(x), len(xv))
    assert 0 < support.sum() < len(hd)
    assert np.all(np.any(hd.nodes[support, :3] >= len(x), axis=1))

    def subset(mask):
        return HingeData(hd.nodes[mask], hd.sign[mask], hd.inv_ell[mask], hd.width[mask],
                         hd.D[mask])

    f_s, _ = bending_step_numpy(x, xv, subset(support), M0[support].copy(), k0[support].copy())
    f_i, _ = bending_step_numpy(x, xv, subset(~support), M0[~support].copy(),
                                k0[~support].copy())
    f, _, fs = numba_step(x, xv, hd, M0.copy(), k0.copy(), with_support=True)
    scale = np.abs(f).max()
    assert np.abs(fs - f_s).max() <= 1e-12 * scale
    assert np.abs(f - fs - f_i).max() <= 1e-12 * scale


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
    edge_moment_pass(x.ravel(), np.zeros(0), len(x), ends, sign, width, 0.7, f, np.zeros(0))
    assert np.abs(f.reshape(-1, 3) - f_ref).max() <= 1e-13 * np.abs(f_ref).max()
    # a couple: no net force; its moment about the inner node is m·w·b_out
    assert np.abs(f_ref.sum(axis=0)).max() < 1e-12 * np.abs(f_ref).max()


# --------------------------------------------------------------------------- the term

def test_term_conforms_and_runs_the_kernel():
    """YarnBending is a ForceTerm; its pass is the kernel's, its clamp hinges follow the clamp."""
    from fenicsx_drape.physics.loads import Clamp
    from fenicsx_drape.physics.term import ForceTerm
    from fenicsx_drape.physics.yarn_bending import YarnBending

    points, cells, x, xv, hd = lattice_state(angle=0.0, diagonals="one_way", seed=4)

    class Ply:
        pass

    ply = Ply()
    ply.x = x.ravel().copy()
    ply.X = np.column_stack([points, np.zeros(len(points))]).ravel()
    ply.mass = np.repeat(6.3e-10 * nodal_areas(points, cells), 3)
    term = YarnBending(ply, hd, virtual=xv, virtual_clamps=())
    assert isinstance(term, ForceTerm)
    term.cell_pass()
    f_ref, _ = bending_step_numpy(x, xv, hd, np.zeros(len(hd)), np.zeros(len(hd)))
    assert np.abs(term.force().reshape(-1, 3) - f_ref).max() <= 1e-12 * np.abs(f_ref).max()
    dt, what = term.stable_time_step(None)
    assert 0.0 < dt < math.inf and "bending" in what
    # a clamp turning its edge by 30° about y moves the virtual nodes rigidly about its centre
    V = xv.copy()
    clamp = Clamp(name="c", ply=0, nodes=np.zeros(0, np.int64), owned=np.zeros(0, bool),
                  X=np.zeros((0, 3)), center=np.zeros(3), A=np.eye(3), displacement=np.zeros(3),
                  rotation_axis=np.array([0.0, 1.0, 0.0]), rotation_angle=math.radians(30.0),
                  ramp="none", ramp_time=1.0)
    term = YarnBending(ply, hd, virtual=V, virtual_clamps=[(clamp, np.arange(len(V)))])
    term.prescribe(0.5)
    Q = rotation([0.0, 1.0, 0.0], math.radians(30.0))
    assert np.allclose(term.xv.reshape(-1, 3), V @ Q.T)


# --------------------------------------------------------------------------- verification

import numba  # noqa: E402


@numba.njit(cache=True)
def relax(x, v, mass, fixed, springs, k_spring, L0, g_force, damping, dt, steps,
          xv, nodes, sign, inv_ell, width, D, M, kappa, f, acc, moment_ends, moment_sign,
          moment_width, moment, ramp_steps):
    """Damped central differences on a strip: yarn-stretch springs k = C A_e/|E|² on the
    warp and weft edges (the real C, no scaling), the yarn bending pass, gravity and a ramped
    follower end moment; mass-proportional damping c. ``fixed`` (3 n,) marks the entries
    held. Returns the last step's max |v|."""
    n = len(mass)
    fh = np.zeros(xv.size)
    support = np.zeros(len(sign), dtype=np.bool_)     # no support share wanted here
    fs, fsh = np.zeros(0), np.zeros(0)
    blk = np.zeros(HB_ROWS * HINGE_BLOCK)            # the pass's block buffer (hinge_block)
    vmax = 0.0
    for step in range(steps):
        f[:] = 0.0
        bending_pass(x, xv, n, nodes, sign, inv_ell, width, D, M, kappa, f, fh, acc, support,
                     fs, fsh, blk)
        for e in range(len(k_spring)):
            i, j = springs[e, 0], springs[e, 1]
            dx = x[3 * j] - x[3 * i]
            dy = x[3 * j + 1] - x[3 * i + 1]
            dz = x[3 * j + 2] - x[3 * i + 2]
            le = math.sqrt(dx * dx + dy * dy + dz * dz)
            T = k_spring[e] * (le - L0[e]) / le
            f[3 * i] -= T * dx
            f[3 * i + 1] -= T * dy
            f[3 * i + 2] -= T * dz
            f[3 * j] += T * dx
            f[3 * j + 1] += T * dy
            f[3 * j + 2] += T * dz
        # external: −f_int + gravity + moment (the edge moment pass adds +f_ext; negate f_int)
        for k in range(3 * n):
            f[k] = -f[k] + g_force[k]
        if len(moment_width):
            s = min(1.0, step / ramp_steps) if ramp_steps > 0 else 1.0
            s = s * s * (3.0 - 2.0 * s)
            edge_moment_pass(x, xv, n, moment_ends, moment_sign, moment_width, s * moment, f, fh)
        vmax = 0.0
        a = 1.0 - 0.5 * damping * dt
        b = 1.0 / (1.0 + 0.5 * damping * dt)
        for i in range(n):
            for r in range(3):
                k = 3 * i + r
                if fixed[k]:
                    continue
                v[k] = (a * v[k] + dt * f[k] / mass[i]) * b
                x[k] += dt * v[k]
                if abs(v[k]) > vmax:
                    vmax = abs(v[k])
    return vmax


def strip(L, s, angle, D, clamp=True):
    """A strip L × s (one lattice cell wide) along x, its yarn family along x bending with D
    (D11 for warp, D22 for weft: the other is zero), clamped at x = 0."""
    points, cells = aligned_lattice((L, s), (0.0, 0.0), angle, s, "one_way")
    warp, weft = yarn_lines(points, cells, angle)
    clamped = points[:, 0] < 1e-9
    parts = [yarn_hinges(points, cells, warp, weft)]
    V = np.zeros((0, 2))
    if clamp:
        hc, V = end_hinges(points, cells, warp, weft, clamped)
        parts.append(hc)
    h = Hinges.concatenate(parts)
    along = warp if angle == 0.0 else weft
    D11, D22 = (D, 0.0) if along is warp else (0.0, D)
    hd = HingeData.from_hinges(h, D11, D22)
    keep = hd.D > 0
    hd = HingeData(np.ascontiguousarray(hd.nodes[keep]), hd.sign[keep], hd.inv_ell[keep],
                   hd.width[keep], hd.D[keep])
    # yarn springs: every warp and weft edge, A_e = |E| × its width (half a cell on the sides)
    springs, area = [], []
    for lines in (warp, weft):
        for k in range(lines.n_lines):
            ln = lines.line(k)
            for i, j in zip(ln[:-1], ln[1:]):
                springs.append((i, j))
        # width of each edge: the cross gap of the strip (s/2 per line) or tributary length
    n_yarn = len(springs)
    # the cell diagonals: a strip one cell wide with pin-jointed cells and no twist stiffness
    # (D12 = 0, weft lines of two nodes carry no hinge) is a mechanism; the diagonal keeps each
    # cell a rigid rectangle in its plane, which a cylindrical bend leaves unchanged
    yarn = {tuple(sorted(e)) for e in springs}
    springs += [e for e in map(tuple, mesh_edges(cells)) if e not in yarn]
    springs = np.asarray(springs, dtype=np.int64)
    E = points[springs[:, 1]] - points[springs[:, 0]]
    L0 = np.linalg.norm(E, axis=1)
    across = np.abs(E[:, 1]) > np.abs(E[:, 0])
    areas = nodal_areas(points, cells)
    # along the strip: half the strip width per line; across: the nodes' lengths along x;
    # diagonals: the strip width
    w = np.where(across, 0.5 * (areas[springs[:, 0]] + areas[springs[:, 1]]) / (0.5 * s),
                 0.5 * s)
    w[n_yarn:] = s
    return points, cells, along, hd, V, springs, L0, w


def run_strip(L, s, angle, D, rho, C, g=0.0, moment=0.0, T=1.0, damping=26.0, planar=False):
    points, cells, along, hd, V, springs, L0, w = strip(L, s, angle, D)
    n = len(points)
    # the strip's mass per node: ρ_A × half the strip width × the node's length along x (the
    # P1 row sum of a "one_way" lattice puts s²/3 and s²/6 at opposite corners: a load that
    # twists a strip one cell wide)
    xs = np.unique(points[:, 0])
    lx = np.interp(points[:, 0], xs, 0.5 * (np.diff(xs, prepend=xs[0]) + np.diff(xs, append=xs[-1])))
    mass = rho * 0.5 * s * lx
    fixed = points[:, 0] < 1e-9
    k_spring = C * w / L0
    lam = (np.bincount(springs.ravel(), np.repeat(4.0 * k_spring, 2), minlength=n) / mass).max()
    lam += chain_eigenvalue_bound(np.column_stack([points, np.zeros(n)]), hd, mass, n, fixed)
    dt = 0.9 * 2.0 / math.sqrt(lam)
    steps = int(math.ceil(T / dt))
    x = np.column_stack([points, np.zeros(n)]).ravel()
    v = np.zeros_like(x)
    gf = np.zeros_like(x)
    gf[2::3] = -g * mass
    gf[2::3][fixed] = 0.0
    xv = np.column_stack([V, np.zeros(len(V))]).ravel()
    ends = np.zeros((0, 4), np.int64)
    esign = np.zeros((0, 2))
    ewidth = np.zeros(0)
    if moment:
        end, inner, sig = line_ends(along)
        far = points[end, 0] > L - 1e-9
        end, inner, sig = end[far], inner[far], sig[far]
        ends = np.stack([inner, end, end, end], axis=1)
        # cross chord: the edge across the strip at the end (the other line's end node)
        other = np.array([end[1], end[0]]) if len(end) == 2 else end
        ends[:, 2] = np.where(points[other, 1] < points[end, 1], other, end)
        ends[:, 3] = np.where(points[other, 1] < points[end, 1], end, other)
        esign = np.stack([np.full(len(end), FAMILY_SIGN[along.family]), sig], axis=1)
        ewidth = np.full(len(end), 0.5 * s)
    M, kappa, f, acc = np.zeros(len(hd)), np.zeros(len(hd)), np.zeros_like(x), np.zeros(1)
    held = np.repeat(fixed, 3)
    if planar:
        held[1::3] = True
    vmax = relax(x, v, mass, held, springs, k_spring, L0, gf, damping, dt, steps, xv,
                 hd.nodes, hd.sign, hd.inv_ell, hd.width, hd.D, M, kappa, f, acc, ends, esign,
                 ewidth, moment, int(0.3 * steps))
    x = x.reshape(-1, 3)
    tip = points[:, 0] > L - 1e-9
    stretch = np.linalg.norm(x[springs[:, 1]] - x[springs[:, 0]], axis=1) - L0
    membrane = float(np.sum(0.5 * k_spring * stretch ** 2))
    bending = float(np.sum(0.5 * hd.width / hd.inv_ell * M * kappa))
    return x[tip].mean(axis=0), membrane, bending, vmax, steps, dt


def heavy_elastica(L, q_over_D):
    """Tip (x, z) of the heavy elastica EI θ'' = −q(L − s) cos θ, θ(0) = 0, θ'(L) = 0 (θ the
    slope downwards), solved by collocation."""
    from scipy.integrate import solve_bvp, quad

    def rhs(s, y):
        return np.vstack([y[1], -q_over_D * (L - s) * np.cos(y[0])])

    def bc(ya, yb):
        return np.array([ya[0], yb[1]])

    s = np.linspace(0.0, L, 401)
    guess = np.vstack([0.5 * q_over_D * L ** 3 / 6 * (1 - (1 - s / L) ** 3) / L ** 2 * 3,
                       np.zeros_like(s)])
    sol = solve_bvp(rhs, bc, s, guess, tol=1e-10, max_nodes=100000)
    assert sol.success
    x_tip = quad(lambda t: math.cos(sol.sol(t)[0]), 0.0, L, epsabs=1e-12, limit=200)[0]
    z_tip = -quad(lambda t: math.sin(sol.sol(t)[0]), 0.0, L, epsabs=1e-12, limit=200)[0]
    return x_tip, z_tip


RHO, G, D22, C, L_CANT = 6.3e-10, 9810.0, 4.3, 1e4, 150.0


@pytest.mark.slow
@pytest.mark.parametrize("angle", [0.0, 90.0])
def test_heavy_elastica_cantilever(angle):
    """A G1151 strip (D = 4.3 N·mm, ρ_A = 6.3e-10 t/mm², L = 150 mm, C = 1e4 N/mm unscaled)
    along the warp (0°) or the weft (90°), clamped, damped to rest under its own weight: the
    tip deflection within 0.5 % of the heavy elastica at 5 mm, converging O(h²) over
    20/10/5 mm, the yarn-stretch energy below 0.1 % of the bending energy."""
    x_ref, z_ref = heavy_elastica(L_CANT, RHO * G / D22)
    errs = []
    for s in (20.0, 10.0, 5.0):
        tip, membrane, bending, vmax, steps, dt = run_strip(L_CANT, s, angle, D22, RHO, C, g=G,
                                                            T=1.2)
        err = abs(tip[2] - z_ref) / abs(z_ref)
        errs.append(err)
        print(f"h = {s:g} mm: tip z {tip[2]:.4f} (elastica {z_ref:.4f}), error {100 * err:.3f} %, "
              f"membrane/bending {membrane / bending:.2e}, |v|max {vmax:.2e} mm/s, "
              f"{steps} steps of {dt * 1e6:.2f} µs")
        assert vmax < 1e-3 * abs(z_ref)
        assert membrane < 1e-3 * bending
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print("orders", rates)
    assert errs[-1] < 5e-3
    assert np.all(rates > 1.7)


@pytest.mark.slow
@pytest.mark.parametrize("turns", [0.5, 1.0])
def test_end_moment_rollup(turns):
    """An end moment m = turns·2πD/L on a clamped strip (L = 50 mm, 2.5 mm lattice, no
    gravity): the tip at (R sin(L/R), R(1 − cos(L/R))), R = D/m, within 0.1 % of L (at one
    turn, the strip closes its circle). Every node's y is held: with D12 = 0 nothing resists
    the lateral–torsional mode of a strongly bent strip (tests/test_rollup.py's docstring;
    measured here too: it grows from a tenth of a turn), and the closed form is the x–z
    roll-up."""
    L, s, D = 50.0, 2.5, D22
    m = turns * 2 * math.pi * D / L
    R = D / m
    tip, _, _, vmax, steps, dt = run_strip(L, s, 0.0, D, RHO, C, moment=m, T=0.4,
                                           damping=2 * 116.0, planar=True)
    ref = np.array([R * math.sin(L / R), R * (1 - math.cos(L / R))])
    err = np.linalg.norm(tip[[0, 2]] - ref) / L
    print(f"turns {turns}: tip {tip[[0, 2]]}, exact {ref}, error {err:.2e} L, {steps} steps")
    assert err < 1e-3
