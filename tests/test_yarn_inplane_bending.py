"""In-plane (geodesic) yarn bending on the aligned P1 lattice
(fenicsx_drape.physics.yarn_inplane_bending).

References: the definition (NumPy) for the numba pass; finite differences of the energy for the
force; rigid motions (objectivity, zero net force and moment); closed forms: the chords of a
circle (a ply whose warp is bent in plane into arcs of radius R stores ½ D_g/R² per unit area),
the sinusoidal in-plane mode (½ D_g δ² k⁴ ∫ sin², O(h²)), the second variation of a compressed
yarn's in-plane mode ((C12 + N)/λ k² + D_g k_h⁴/λ²) A/2 (test_stability.py's ply on P1), a yarn
on a cylinder (none), and the Gershgorin bound against the assembled operator.
"""

import math

import numpy as np
import pytest
from mpi4py import MPI
from scipy.integrate import dblquad

from fenicsx_drape.model.plies import aligned_lattice
from fenicsx_drape.model.yarn_lines import WARP, nodal_areas, yarn_hinges, yarn_lines
from fenicsx_drape.physics.yarn_bending import (FAMILY_SIGN, HingeData, chain_eigenvalue_bound,
                                                positions, turning_angle)
from fenicsx_drape.physics.yarn_inplane_bending import (YarnInPlaneBending,
                                                        family_eigenvalue_bound,
                                                        in_plane_bending_numpy,
                                                        in_plane_bending_pass,
                                                        in_plane_turning_angle,
                                                        in_plane_turning_angle_gradient)
from fenicsx_drape.scene import SceneError, validate

DG_WARP, DG_WEFT = 7.0, 3.0


def lattice(size=(40.0, 30.0), angle=0.0, h=5.0, diagonals="centre", Dw=DG_WARP, Df=DG_WEFT):
    """(points, cells, hinges) of an aligned lattice's interior hinges, D the in-plane D_g."""
    points, cells = aligned_lattice(size, (0.0, 0.0), angle, h, diagonals)
    warp, weft = yarn_lines(points, cells, angle)
    return points, cells, HingeData.from_hinges(yarn_hinges(points, cells, warp, weft), Dw, Df)


def rough(points, seed=0):
    """A doubly curved, sheared, in-plane waved and noisy state (normal and geodesic yarn
    curvature everywhere)."""
    rng = np.random.default_rng(seed)
    X, Y = points[:, 0], points[:, 1]
    x = np.column_stack([X + 0.05 * Y + 0.6 * np.sin(Y / 7.0), Y + 0.8 * np.sin(X / 9.0),
                         0.01 * X ** 2 - 0.004 * Y ** 2 + 0.002 * X * Y])
    return x + 0.05 * rng.standard_normal(x.shape)


def numba_force(x, hd, xh=None):
    """(f (n, 3), energy) of the numba pass."""
    xh = np.zeros((0, 3)) if xh is None else xh
    f = np.zeros(x.size)
    fh = np.zeros(xh.size)
    e = in_plane_bending_pass(np.ascontiguousarray(x).ravel(), xh.ravel(), len(x), hd.nodes,
                              hd.sign, hd.inv_ell, hd.width, hd.D, f, fh)
    return f.reshape(-1, 3), e


def energy(x, hd):
    P = [positions(x, np.zeros((0, 3)), hd.nodes[:, k]) for k in range(5)]
    psi = in_plane_turning_angle(*P, hd.sign)
    return float(np.sum(0.5 * hd.width * hd.D * psi ** 2 * hd.inv_ell))


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * Kx + (1 - math.cos(angle)) * Kx @ Kx


# --------------------------------------------------------------------------- the definition

@pytest.mark.parametrize("angle,diagonals", [(0.0, "centre"), (30.0, "one_way")])
def test_numba_equals_the_definition(angle, diagonals):
    points, _, hd = lattice(angle=angle, diagonals=diagonals)
    for seed in (1, 2):
        x = rough(points, seed)
        f_ref, e_ref = in_plane_bending_numpy(x, np.zeros((0, 3)), hd)
        f, e = numba_force(x, hd)
        assert np.abs(f_ref).max() > 1e-2 and e_ref > 1e-3          # a real force
        assert np.abs(f - f_ref).max() <= 1e-12 * np.abs(f_ref).max()
        assert abs(e - e_ref) <= 1e-12 * e_ref


def test_gradient_of_a_single_hinge():
    """∂ψ/∂x of one hinge in every coordinate against central differences, for a hinge that
    turns both within and out of its surface (the frame's variation through u and w counts),
    and for both families' sign s."""
    rng = np.random.default_rng(5)
    for s in FAMILY_SIGN:
        P = [rng.standard_normal((1, 3)) * 0.2 + np.array(o, float)[None]
             for o in ([-1, 0, 0], [0, 0, 0], [1, 0.3, 0.5], [0, -1, 0], [0.1, 1, 0])]
        sv = np.array([s])
        psi, *grads = in_plane_turning_angle_gradient(*P, sv)
        assert abs(psi[0]) > 0.1
        assert abs(turning_angle(*P, sv)[0]) > 0.1
        eps = 1e-7
        for k in range(5):
            for d in range(3):
                Pp = [p.copy() for p in P]
                Pm = [p.copy() for p in P]
                Pp[k][0, d] += eps
                Pm[k][0, d] -= eps
                fd = (in_plane_turning_angle(*Pp, sv) - in_plane_turning_angle(*Pm, sv))[0]
                assert abs(grads[k][0, d] - fd / (2 * eps)) < 1e-7


def test_force_is_the_gradient_of_the_energy():
    """f_i = ∂Π_g/∂x_i: central differences (step 1e-6 mm) of Π_g = Σ c D_g ψ²/(2ℓ), every
    node and direction of a rough state, to 1e-6 relative."""
    points, _, hd = lattice(size=(20.0, 15.0), angle=30.0, h=5.0, diagonals="one_way")
    x = rough(points, 3)
    f, _ = numba_force(x, hd)
    eps = 1e-6
    fd = np.zeros_like(x)
    for i in range(len(x)):
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, d] += eps
            xm[i, d] -= eps
            fd[i, d] = (energy(xp, hd) - energy(xm, hd)) / (2 * eps)
    assert np.abs(fd).max() > 1e-2
    assert np.abs(f - fd).max() <= 1e-6 * np.abs(fd).max()


def test_objectivity_and_zero_net_force_and_moment():
    """A rigid rotation (2.4 rad about an oblique axis) and translation of a rough state: the
    same energy, the force rotated with it; the force has no resultant and no moment (it is
    the gradient of an energy invariant under rigid motions). A flat ply moved rigidly has no
    in-plane turning and no force."""
    points, _, hd = lattice(angle=30.0)
    x = rough(points, 7)
    f1, e1 = numba_force(x, hd)
    Q, c = rotation([1.0, 2.0, 0.5], 2.4), np.array([3.0, -2.0, 11.0])
    f2, e2 = numba_force(x @ Q.T + c, hd)
    scale = np.abs(f1).max()
    assert e2 == pytest.approx(e1, rel=1e-12)
    assert np.abs(f2 - f1 @ Q.T).max() <= 1e-11 * scale
    assert np.abs(f1.sum(axis=0)).max() <= 1e-11 * scale
    moment = np.cross(x, f1).sum(axis=0)
    assert np.abs(moment).max() <= 1e-11 * scale * np.abs(x).max()
    X = np.column_stack([points, np.zeros(len(points))])
    f0, e0 = numba_force(X @ Q.T + c, hd)
    assert np.abs(f0).max() < 1e-12 and e0 < 1e-24


# --------------------------------------------------------------------------- closed forms

def test_warp_bent_in_plane_into_circular_arcs():
    """The flat ply mapped onto the plane by X, Y → the polar point at radius R + Y and angle
    X/R: every warp line an arc of radius R + Y whose chords subtend X-spacing/R, every weft
    line a straight ray. So each warp hinge turns by exactly |ψ| = h/R within the plane, with
    the sign of the P2 κ_g = (n × e)·p/|e|³ of the map (clockwise seen from n = +z: negative),
    |κ_g| = 1/R per reference length (the P2 κ_g, per current length, is 1/(R + Y): the two
    differ by the warp's stretch (R + Y)/R), the weft none, nothing out of the plane, and
    Π_g = ½ D_g,warp (1/R)² Σ A_warp, Σ A_warp = W (L − h) (the ply less the half cells at the
    free yarn ends): ½ D_g/R² per unit area."""
    L, W, h, R = 40.0, 30.0, 5.0, 60.0
    points, _, hd = lattice(size=(L, W), h=h)
    X, Y = points[:, 0], points[:, 1]
    x = np.column_stack([(R + Y) * np.sin(X / R), (R + Y) * np.cos(X / R) - R, np.zeros(len(X))])
    P = [positions(x, np.zeros((0, 3)), hd.nodes[:, k]) for k in range(5)]
    psi = in_plane_turning_angle(*P, hd.sign)
    warp = hd.sign == FAMILY_SIGN[WARP]
    # the P2 geodesic curvature of the map at (X, Y) = (10, 5): e = x,X, p = x,XX, n = +z
    Xc, Yc = 10.0, 5.0
    e = (R + Yc) / R * np.array([np.cos(Xc / R), -np.sin(Xc / R), 0.0])
    p = -(R + Yc) / R ** 2 * np.array([np.sin(Xc / R), np.cos(Xc / R), 0.0])
    kappa_g = np.dot(np.cross([0.0, 0.0, 1.0], e), p) / np.linalg.norm(e) ** 3
    assert kappa_g == pytest.approx(-1.0 / (R + Yc), rel=1e-12)
    assert np.abs(psi[warp] + h / R).max() < 1e-13
    assert np.abs(psi[~warp]).max() < 1e-13
    assert np.abs(turning_angle(*P, hd.sign)).max() < 1e-13     # no out-of-plane turn
    area = hd.width / hd.inv_ell
    assert area[warp].sum() == pytest.approx(W * (L - h), rel=1e-13)
    _, e_h = numba_force(x, hd)
    assert e_h == pytest.approx(0.5 * DG_WARP / R ** 2 * W * (L - h), rel=1e-12)


def test_yarns_on_a_cylinder_do_not_turn_in_plane():
    """A ply wrapped round a cylinder (warp round it, weft along the axis): the warp lines are
    normal sections (K ∥ b), the weft lines straight: ψ = 0 at every hinge, out-of-plane turn
    h/R on the warp."""
    R, h = 20.0, 5.0
    points, _, hd = lattice(size=(40.0, 30.0), h=h)
    X, Y = points[:, 0], points[:, 1]
    x = np.column_stack([R * np.sin(X / R), Y, R * np.cos(X / R)])
    P = [positions(x, np.zeros((0, 3)), hd.nodes[:, k]) for k in range(5)]
    assert np.abs(in_plane_turning_angle(*P, hd.sign)).max() < 1e-13
    warp = hd.sign == FAMILY_SIGN[WARP]
    assert np.abs(np.abs(turning_angle(*P, hd.sign)[warp]) - h / R).max() < 1e-13


@pytest.mark.parametrize("diagonals", ["one_way", "centre"])
def test_sinusoidal_in_plane_mode_converges_to_the_closed_form(diagonals):
    """As tests/test_inplane_bending.py's P2 test: the warp turned in plane by w = δ sin(k s)
    across it (s along the warp, δ = 1e-4 mm, wavelength 20 mm, 40 x 20 mm ply):
    Π_g = ½ D_g δ² k⁴ ∫ sin²(k s) dA₀ to first order, the weft (moved rigidly) adds nothing.
    On the lattice ψ = δ (2 − 2 cos kh)/h sin(k s), so Π_g is the closed form times
    [(2 − 2 cos kh)/(kh)²]² (the half cells missing at the free yarn ends, where sin² = 0, add
    O(h³)): an error O(h²), k²h²/6. Measured 23 / 6.4 / 1.6 % at h = 4 / 2 / 1 (P2: 15 / 3.4 /
    0.8 %)."""
    size = (40.0, 20.0)
    k, delta = 2.0 * np.pi / 20.0, 1e-4
    exact = 0.5 * DG_WARP * delta ** 2 * k ** 4 * dblquad(
        lambda y, xx: np.sin(k * xx) ** 2, 0, size[0], 0, size[1])[0]
    errors = []
    for h in (4.0, 2.0, 1.0):
        points, _, hd = lattice(size=size, h=h, diagonals=diagonals)
        x = np.column_stack([points, np.zeros(len(points))])
        x[:, 1] += delta * np.sin(k * points[:, 0])
        e_h = numba_force(x, hd)[1]
        symbol = ((2.0 - 2.0 * np.cos(k * h)) / (k * h) ** 2) ** 2
        assert e_h == pytest.approx(exact * symbol, rel=1e-3)
        errors.append(abs(e_h / exact - 1.0))
    print(f"{diagonals}: errors {errors}")
    assert errors[-1] < 0.02
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5     # second order


# --------------------------------------------------------------------------- stable step

def test_largest_eigenvalue_is_under_the_gershgorin_bound():
    """K v = λ M v for the term alone at the flat ply (dense tangent by central differences of
    the force, free edges, P1 lumped mass): symmetric, positive semidefinite, λ_max under
    family_eigenvalue_bound (the larger of the families' Gershgorin bounds, what the term adds
    to the membrane's λ) and not far under it; the two families' modes do not mix (the bound of
    both families' rows summed is about twice as far)."""
    rho = 1.0
    points, cells, hd = lattice(size=(20.0, 15.0), h=2.5, diagonals="one_way")
    X = np.column_stack([points, np.zeros(len(points))])
    n = X.size
    K = np.zeros((n, n))
    eps = 1e-6
    for j in range(n):
        xp, xm = X.ravel().copy(), X.ravel().copy()
        xp[j] += eps
        xm[j] -= eps
        K[:, j] = (numba_force(xp.reshape(-1, 3), hd)[0] -
                   numba_force(xm.reshape(-1, 3), hd)[0]).ravel() / (2 * eps)
    assert np.abs(K - K.T).max() <= 1e-7 * np.abs(K).max()
    mass = rho * nodal_areas(points, cells)
    s = 1.0 / np.sqrt(np.repeat(mass, 3))
    lam = np.linalg.eigvalsh(0.5 * (K + K.T) * np.outer(s, s))
    bound = family_eigenvalue_bound(X, hd, mass, len(points))
    summed = chain_eigenvalue_bound(X, hd, mass, len(points))
    print(f"λ_max / bound = {lam[-1] / bound:.3f} (rows of both families summed: "
          f"{lam[-1] / summed:.3f})")
    assert lam[0] > -1e-8 * lam[-1]
    assert lam[-1] <= bound
    assert lam[-1] >= 0.5 * bound
    assert summed >= 1.3 * bound


# --------------------------------------------------------------------------- in the model

def compressed_ply(stretch, in_plane, h=1.25):
    """test_stability.stretched_ply on P1 (60 x 30 mm, warp along x, C11 = 100 N/mm, no
    out-of-plane bending) with the warp compressed by λ = ``stretch`` and in-plane yarn bending
    D_g = ``in_plane`` on the hinges: (solver, X, x, f about the frozen state)."""
    from test_stability import stretched_ply
    return stretched_ply(stretch, "warp", n=20, degree=1, mesh_size=h, in_plane_bending=in_plane)


@pytest.mark.parametrize("half_waves", [2, 8])
def test_in_plane_bending_restores_the_stability_of_short_modes_of_a_compressed_yarn(half_waves):
    """As tests/test_inplane_bending.py's P2 test, on P1: the warp compressed beyond the shear
    stiffness (λ = 0.998: N = C ln λ = −0.200 N/mm, C12 + N = −0.112 N/mm), the in-plane mode
    v = sin(k X) across it, k = π m/L. The hinges add to the second variation of the internal
    work exactly

        Σ_h (c_h D_g/ℓ_h) (δψ_h)² = D_g k_h⁴/λ² · L W/2,   k_h² = (2 − 2 cos kh)/h²,

    (δψ = (v_a − 2 v_c + v_b)/(λ h) on segments of current length λh; Σ_j sin²(π m j/N) = N/2
    on a line of N segments; the widths of the lines add up to W): D_g k⁴/λ² A/2 to O(h²)
    (κ_g per reference length: P2's, per current length, has λ⁴). So with D_g = 2 N·mm the
    long mode (m = 2, 60 mm wavelength) stays unstable and the short one (m = 8, 15 mm) is
    stable: the instability keeps the width √(D_g/|C12 + N|) ≈ 4 mm of the material."""
    stretch, Dg, L, W, h = 0.998, 2.0, 60.0, 30.0, 1.25
    k = np.pi * half_waves / L
    kh4 = ((2.0 - 2.0 * np.cos(k * h)) / h ** 2) ** 2
    bending_part = Dg * kh4 / stretch ** 2 * L * W / 2
    results = {}
    for in_plane in (0.0, Dg):
        solver, X, x0, force = compressed_ply(stretch, in_plane, h)
        names = [t.name for t in solver.plies[0].terms]
        assert ("in-plane bending" in names) == (in_plane > 0.0)
        v = np.zeros_like(X)
        v[:, 1] = np.sin(k * X[:, 0])
        v = v.ravel()
        eps = 1e-4
        results[in_plane] = v @ (force(x0 + eps * v) - force(x0 - eps * v)) / (2 * eps)
    print(f"m = {half_waves}: v·K·v = {results[Dg]:.5g}, without in-plane bending "
          f"{results[0.0]:.5g}; hinges {results[Dg] - results[0.0]:.6g} "
          f"(closed form {bending_part:.6g}, continuum {Dg * k ** 4 / stretch ** 2 * L * W / 2:.6g})")
    assert results[0.0] < 0.0                                  # unstable without it
    assert results[Dg] - results[0.0] == pytest.approx(bending_part, rel=1e-6)
    assert (results[Dg] > 0.0) == (half_waves == 8)


def _scene(in_plane, D12=0.0, degree=1, D11=0.0):
    return {"scene": {"name": "ip1"},
            "material": {"m": {"areal_density": 6.3e-10, "thickness": 1.3, "C11": 100.0,
                               "C22": 100.0, "C12": [0.088], "D11": D11, "D12": D12,
                               "in_plane_bending": in_plane}},
            "ply": [{"name": "p", "material": "m", "size": [40.0, 20.0],
                     "mesh": {"kind": "aligned", "size": 5.0, "degree": degree}}],
            "solver": {"end_time": 1e-3, "progress_interval": 0.0}, "output": {"frames": 0}}


def test_scene_on_degree_1_builds_the_term_and_its_stable_step():
    """Degree 1 with in_plane_bending > 0 is accepted (D12 still refused); the ply gets the
    term (with or without out-of-plane yarn bending), whose λ is the whole lattice's
    family_eigenvalue_bound with D_g (16 max(D_g,warp, D_g,weft)/(ρ_A ℓ⁴) inside a uniform
    5 mm lattice, more at the edges' lighter nodes; on one process that of its hinges) and adds
    to the membrane's: the step is 2/√(λ_m + λ_g). A ply without in_plane_bending has no such
    term."""
    from fenicsx_drape.run import prepare
    quiet = dict(log=lambda *a, **k: None)
    with pytest.raises(SceneError, match="D12"):
        validate(_scene(10.0, D12=1.0), "ip1.toml")
    rho, s = 6.3e-10, 5.0
    for D11 in (0.0, 10.5):
        solver = prepare(validate(_scene([7.0, 3.0], D11=D11), "ip1.toml"), MPI.COMM_SELF,
                         **quiet)
        st = solver.plies[0]
        term = st.term("in-plane bending")
        assert isinstance(term, YarnInPlaneBending)
        assert (st.term("bending") is not None) == (D11 > 0.0)
        assert np.isin(term.hinges.D, [7.0, 3.0]).all() and len(term.hinges) > 0
        lam = term.eigenvalue(MPI.COMM_SELF)
        interior = 16.0 * 7.0 / (rho * s ** 4)
        assert interior <= lam <= 4.0 * interior
        X = st.ply.X.reshape(-1, 3)
        assert lam == pytest.approx(family_eigenvalue_bound(X, term.hinges, st.ply.mass[0::3],
                                                            len(X)), rel=1e-12)
        membrane = st.term("membrane")
        assert term in membrane.same_dofs
        crit, what = membrane.stable_time_step(MPI.COMM_SELF)
        assert "in-plane bending" in what
        lam_m = (2.0 / crit) ** 2 - lam
        assert lam_m > 0.0
        st.ply.x[:] = (st.ply.X.reshape(-1, 3) + 0.01 * np.sin(st.ply.X.reshape(-1, 3))).ravel()
        st.internal_force()
        assert term.energy() > 0.0
    solver = prepare(validate(_scene(0.0, D11=10.5), "ip1.toml"), MPI.COMM_SELF, **quiet)
    assert solver.plies[0].term("in-plane bending") is None


@pytest.mark.mpi
def test_wrinkle_scene_on_p1_one_and_two_ranks_agree(tmp_path):
    """demos/hemisphere_wrinkle.toml (in_plane_bending = 10 N·mm) on P1, 15 mm cells, short
    (test_mpi.py's shortened hemisphere: 8 mm of stroke in 0.01 s, the punch starting on the
    ply): the hinges that straddle the partition read their halo nodes by the term's own
    exchange; probe positions agree to 1e-8 of their size and the energies to 1e-6, as the
    other single-ply demos (test_mpi.py)."""
    from test_mpi import mpirun
    sets = ["solver.end_time=0.01", "tooling.punch_stroke=8.0", "tooling.punch_gap=0.0",
            "output.frames=0", "solver.progress_interval=0.0", "ply.0.mesh.size=15.0",
            "ply.0.mesh.degree=1"]
    extra = [a for s in sets for a in ("--set", s)]
    r1 = mpirun(1, "demos/hemisphere_wrinkle.toml", tmp_path / "np1", extra)
    r2 = mpirun(2, "demos/hemisphere_wrinkle.toml", tmp_path / "np2", extra)
    assert r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    assert "in-plane bending" in r1["time_step_info"]["limited_by"]
    names = sorted(r1["probes"])
    p1 = np.array([r1["probes"][n]["position"] for n in names])
    p2 = np.array([r2["probes"][n]["position"] for n in names])
    u1 = np.array([r1["probes"][n]["displacement"] for n in names])
    assert np.abs(u1).max() > 0.1                         # something moved
    assert np.abs(p1 - p2).max() <= 1e-8 * np.abs(p1).max()
    for key in ("internal", "kinetic", "bending"):
        assert r2["energies"][key] == pytest.approx(r1["energies"][key], rel=1e-6)
