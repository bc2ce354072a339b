r"""Unit tests of the fibre-frame hypoelastic kernel (fenicsx_drape/material.py) in isolation.

Everything is driven through ``material.update_points`` on flat arrays of points and compared
with closed forms computed here (numpy/scipy and tests/references.py), never with the kernel's
own helpers. docs/method.md §2–3 define the law. No dolfinx.

Conventions: F is 3x2 (reference plane → space), ``E3 = [[1,0],[0,1],[0,0]]`` the undeformed
state, state = ([N]_g11, [N]_g22, [N]_g12, [N]_h11, [N]_h22, [N]_h12) per point, S = (S11, S22,
S12) the second Piola–Kirchhoff resultant per reference length.

Pure shear ("picture frame" kinematics, references.picture_frame_affine) with a1 = e1,
a2 = e2:  F(γ) = [[cos γ/2, sin γ/2], [sin γ/2, cos γ/2], [0, 0]], fibres inextensible,
fibre angle 90° − γ, U = F (no rotation), J = cos γ.
"""

import math
import os
import sys

import numpy as np
import pytest
from scipy import linalg

from fenicsx_drape.physics import material

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import references as ref  # noqa: E402

G1151_C12 = [0.088, -0.83, 2.92, -4.01, 2.03]
#: an arbitrary non-monotone table (γ rad, C12 N/mm) whose last point (0.7 rad) lies below 50°
TABLE_C12 = [[0.0, 0.088], [0.15, 0.04], [0.3, 0.035], [0.5, 0.09], [0.7, 0.30]]
E3 = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


# --------------------------------------------------------------------------------------------
# helpers (drivers of the kernel and independent closed forms)
# --------------------------------------------------------------------------------------------

def law_poly(C11=1.0e4, C22=8.0e3, coeffs=G1151_C12, cf=1.0):
    return material.FabricLaw(C11=C11, C22=C22, c12_kind=material.C12_POLYNOMIAL,
                              c12_coeffs=np.asarray(coeffs, dtype=float), compression_factor=cf)


def law_table(C11=1.0e4, C22=8.0e3, table=TABLE_C12):
    return material.FabricLaw(C11=C11, C22=C22, c12_kind=material.C12_TABLE,
                              c12_table=np.asarray(table, dtype=float))


def run_path(F_path, a1, a2, law, state0=None):
    """Drive ``update_points`` along a path.

    F_path: (K+1, n, 3, 2) or (K+1, 3, 2) (one point); a1, a2: (n, 2) or (2,).
    Returns (states (K, n, 6), S (K, n, 3), gamma (K, n)) after each step, and the final state.
    """
    F_path = np.asarray(F_path, dtype=float)
    if F_path.ndim == 3:
        F_path = F_path[:, None]
    n = F_path.shape[1]
    a1 = np.ascontiguousarray(np.broadcast_to(np.asarray(a1, dtype=float), (n, 2)))
    a2 = np.ascontiguousarray(np.broadcast_to(np.asarray(a2, dtype=float), (n, 2)))
    state = np.zeros((n, 6)) if state0 is None else np.array(state0, dtype=float, copy=True)
    S = np.zeros((n, 3))
    g = np.zeros(n)
    params, data = law.params, law.c12_data
    states, Ss, gs = [], [], []
    for k in range(F_path.shape[0] - 1):
        material.update_points(np.ascontiguousarray(F_path[k]), np.ascontiguousarray(F_path[k + 1]),
                               a1, a2, state, params, data, S, g)
        states.append(state.copy())
        Ss.append(S.copy())
        gs.append(g.copy())
    return np.array(states), np.array(Ss), np.array(gs), state


def pure_shear_F(gamma):
    c, s = math.cos(gamma / 2), math.sin(gamma / 2)
    return np.array([[c, s], [s, c], [0.0, 0.0]])


def random_rotation(rng, min_angle=0.5):
    """3D rotation about a random axis by a large random angle in [min_angle, π)."""
    return ref.rotation_3d(rng.standard_normal(3), rng.uniform(min_angle, math.pi - 1e-3))


def random_path(rng, K=8, theta=0.0):
    """Well-conditioned 3x2 path from E3 for a ply with warp at θ: in fibre coordinates the warp
    is stretched ≈ 15 %, the weft compressed ≈ 10 % and the pair sheared ≈ 0.2 rad, plus random
    parts (amplitude 0.05), a random jitter per step and an out-of-plane component; F = F_fib B₀ᵀ,
    B₀ = [a1 a2], so F a1 and F a2 are the columns of F_fib."""
    D = np.array([[0.15, 0.2], [0.02, -0.1], [0.1, -0.05]]) + 0.05 * rng.standard_normal((3, 2))
    c, s = math.cos(theta), math.sin(theta)
    B0 = np.array([[c, -s], [s, c]])
    path = [E3 @ B0.T]
    for k in range(1, K + 1):
        t = k / K
        path.append((E3 + t * D + 0.01 * rng.standard_normal((3, 2))) @ B0.T)
    path = np.array(path)
    sv = np.linalg.svd(path, compute_uv=False)
    assert sv.min() > 0.4 and sv.max() < 2.5  # well conditioned
    return path


def rel_err(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300)


def stretch_2x2(F):
    """U = √(FᵀF) by scipy (independent of the kernel's closed form), J = det U."""
    C = F.T @ F
    U = np.real(linalg.sqrtm(C))
    return U, np.linalg.det(U)


def S_from_N(F, N):
    """Closed form S = J U⁻¹ N U⁻¹ (docs/method.md §3, step 5), U from scipy."""
    U, J = stretch_2x2(F)
    Ui = np.linalg.inv(U)
    return J * Ui @ N @ Ui


def voigt(S):
    return np.array([S[0, 0], S[1, 1], S[0, 1]])


def tensor(S):
    return np.array([[S[0], S[2]], [S[2], S[1]]])


# --------------------------------------------------------------------------------------------
# 1. Objectivity
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("rotation", ["constant", "per_step"])
def test_objectivity_rotated_path(rotation):
    """1(a) Path F_k and Q_k F_k give the same frame components and S to round-off.

    ``constant``: one large rotation Q for the whole path. ``per_step``: a different, large,
    rotation at every step. The per_step case needs a midpoint stretch built from the metrics
    (U_{n+½} = √(½(Cₙ + Cₙ₊₁)), material.py since 2863d02): the metric of the midpoint
    configuration ½(Qₙ Fₙ + Qₙ₊₁ Fₙ₊₁) of docs/method.md §2–3 depends on Qₙᵀ Qₙ₊₁ and fails this test
    by O(1) for large rotation increments (O(δ·|ΔF|) for an increment δ).
    """
    rng = np.random.default_rng(20241)
    worst_state, worst_S = 0.0, 0.0
    for trial in range(3):
        th = rng.uniform(-math.pi, math.pi)
        path = random_path(rng, theta=th)
        a1 = np.array([math.cos(th), math.sin(th)])
        a2 = np.array([-math.sin(th), math.cos(th)])
        if rotation == "constant":
            Q = random_rotation(rng)
            Qs = [Q] * len(path)
        else:
            Qs = [random_rotation(rng) for _ in path]
        rpath = np.array([Q @ F for Q, F in zip(Qs, path)])
        law = law_poly()
        st0, S0, g0, _ = run_path(path, a1, a2, law)
        st1, S1, g1, _ = run_path(rpath, a1, a2, law)
        assert abs(st0[-1, 0, 0]) > 300 and abs(st0[-1, 0, 4]) > 300   # both families strained
        assert abs(st0[-1, 0, 2]) > 1e-3 and abs(g0[-1, 0]) > 0.05     # and sheared
        worst_state = max(worst_state, rel_err(st1, st0))
        worst_S = max(worst_S, rel_err(S1, S0))
        np.testing.assert_allclose(g1, g0, rtol=0, atol=1e-13)
    print(f"objectivity 1a {rotation}: state {worst_state:.2e}, S {worst_S:.2e} (relative)")
    assert worst_state <= 1e-12, f"state differs by {worst_state:.3e} (relative)"
    assert worst_S <= 1e-12, f"S differs by {worst_S:.3e} (relative)"


def test_zero_stress_under_rigid_rotations_of_undeformed_state():
    """1(b) F_k = Q_k E3, arbitrary large rotations (a different one at each step, including
    half turns about the ply normal and about an in-plane axis, where the midpoint
    configuration ½(Qₙ + Qₙ₊₁)E3 degenerates): S = 0 and state = 0 to round-off,
    |·| ≤ 1e-14 C (C the largest fibre stiffness; measured 6e-16 C)."""
    rng = np.random.default_rng(7)
    Qs = [np.eye(3)] + [random_rotation(rng) for _ in range(40)]
    Qs[10] = Qs[9] @ ref.rotation_3d([0.0, 0.0, 1.0], math.pi)
    Qs[20] = Qs[19] @ ref.rotation_3d([1.0, 2.0, 0.0], math.pi)
    path = np.array([Q @ E3 for Q in Qs])
    for law in (law_poly(), law_table()):
        th = 0.37
        a1 = [math.cos(th), math.sin(th)]
        a2 = [-math.sin(th), math.cos(th)]
        st, S, g, _ = run_path(path, a1, a2, law)
        assert np.all(np.isfinite(S))
        scale = max(law.C11, law.C22)
        print(f"objectivity 1b: max|S|/C = {np.abs(S).max() / scale:.2e}")
        assert np.abs(S).max() <= 1e-14 * scale
        assert np.abs(st).max() <= 1e-14 * scale
        assert np.abs(g).max() <= 1e-14


def test_prestrained_state_unchanged_by_rigid_rotations():
    """1(c) Strain a point (both families + shear), then rotate it rigidly (large, different
    rotation every step): the frame components stay what they were, S too (S is the
    reference-frame conjugate, invariant), and equals the closed form J U⁻¹ N U⁻¹."""
    rng = np.random.default_rng(11)
    path = random_path(rng, K=6)
    a1, a2 = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    law = law_poly()
    st_pre, S_pre, g_pre, state = run_path(path, a1, a2, law)
    F0 = path[-1]
    Qs = [np.eye(3)] + [random_rotation(rng) for _ in range(30)]
    Qs[5] = Qs[4] @ ref.rotation_3d([0.0, 0.0, 1.0], math.pi)   # half turns too
    Qs[15] = Qs[14] @ ref.rotation_3d([2.0, -1.0, 0.0], math.pi)
    rot = np.array([Q @ F0 for Q in Qs])
    st, S, g, _ = run_path(rot, a1, a2, law, state0=state)
    e_state = rel_err(st, np.broadcast_to(st_pre[-1], st.shape))
    e_S = rel_err(S, np.broadcast_to(S_pre[-1], S.shape))
    print(f"objectivity 1c: state {e_state:.2e}, S {e_S:.2e} (relative)")
    assert e_state <= 1e-12
    assert e_S <= 1e-12
    np.testing.assert_allclose(g, g_pre[-1, 0], rtol=0, atol=1e-14)
    # the stress is not trivially zero, and S is J U⁻¹ N U⁻¹ with N rebuilt from the frames
    N, _, _ = material.fibre_frame_resultants(rot[-1][None], a1[None], a2[None], st[-1])
    np.testing.assert_allclose(S[-1, 0], voigt(S_from_N(rot[-1], N[0])), rtol=1e-12,
                               atol=1e-12 * np.abs(S).max())
    assert np.abs(S).max() > 100.0


# --------------------------------------------------------------------------------------------
# 2. Uniaxial fibre tension along warp
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("eps", [1e-5, 3e-5, 1e-4])
def test_uniaxial_small_strain(eps):
    """N11 = C11 ε in one step from the undeformed state (F = diag(1+ε, 1)); the kernel gives
    C11 ε/(1 + ε/2), within 1e-4 relative for ε ≤ 1e-4. Weft and shear components zero."""
    law = law_poly()
    F1 = E3.copy()
    F1[0, 0] = 1.0 + eps
    st, S, g, _ = run_path([E3, F1], [1.0, 0.0], [0.0, 1.0], law)
    N, _, _ = material.fibre_frame_resultants(F1[None], np.array([[1.0, 0]]),
                                              np.array([[0.0, 1]]), st[-1])
    assert N[0, 0, 0] == pytest.approx(law.C11 * eps, rel=1e-4)
    assert abs(N[0, 1, 1]) <= 1e-12 * law.C11 * eps
    assert abs(N[0, 0, 1]) <= 1e-12 * law.C11 * eps
    assert g[-1, 0] == 0.0


def test_uniaxial_large_stretch_integrates_to_log_strain():
    r"""Warp stretched to λ = 2 in M = 1000 equal steps, F = diag(λ, 1):
    [N]_g11 = C11 ln λ within 1e-5 (relative), weft and shear components 0, S11 = J U⁻¹ N U⁻¹
    = C11 ln λ / λ.

    Why the incremental midpoint GN update integrates to the logarithmic strain. With
    F = diag(λ, 1): E11 = (λ² − 1)/2, every U is diagonal and the fibre frame g is the
    identity, so d[N]_g11 = C11 ΔE11 / U²_{n+½,11}. The kernel's midpoint stretch is
    U_{n+½} = √(½(Cₙ + Cₙ₊₁)), U²_{n+½,11} = (λₙ² + λₙ₊₁²)/2, hence with r = λₙ₊₁/λₙ and
    δ = ln r (the exact log-strain increment)

        d[N]_g11 / C11 = (λₙ₊₁² − λₙ²)/(λₙ₊₁² + λₙ²) = (r² − 1)/(r² + 1) = tanh δ
                       = δ − δ³/3 + O(δ⁵),

    a second-order (midpoint-type) rule for ∫ dλ/λ = ln λ. The sum is low by
    Σ δ³/3 ≈ (Δλ²/3) ∫₁^λ dλ/λ³ = Δλ² (1 − λ⁻²)/6: for λ = 2, Δλ = 1e-3 that is 1.25e-7 of C11
    against ln 2 = 0.69 (1.8e-7 relative; ~1000 steps pass 1e-5 with a wide margin, ~150 would
    still pass). With the midpoint *configuration* F_{n+½} = ½(Fₙ + Fₙ₊₁) instead, the increment
    is Δλ/λ̄ = 2x, x = (r − 1)/(r + 1), against ln r = 2 artanh x = 2x + 2x³/3 + …: low by
    Δλ²(1 − λ⁻²)/24, also second order. The test checks the sum against the exact discrete
    sum Σ tanh δ (round-off), against C11 ln λ (< 1e-5) and the defect against
    Δλ²(1 − λ⁻²)/6 (second order with the constant of the rule).
    """
    law = law_poly()
    M, lam_end = 1000, 2.0
    lam = np.linspace(1.0, lam_end, M + 1)
    path = np.repeat(E3[None], M + 1, axis=0)
    path[:, 0, 0] = lam
    st, S, g, _ = run_path(path, [1.0, 0.0], [0.0, 1.0], law)
    n11 = st[:, 0, 0]
    discrete = law.C11 * np.cumsum(np.tanh(np.diff(np.log(lam))))
    np.testing.assert_allclose(n11, discrete, rtol=1e-12)
    np.testing.assert_allclose(n11, law.C11 * np.log(lam[1:]), rtol=1e-5)
    dl = (lam_end - 1.0) / M
    defect = law.C11 * math.log(lam_end) - n11[-1]
    assert defect == pytest.approx(law.C11 * dl ** 2 * (1 - lam_end ** -2) / 6, rel=0.05)
    # weft and shear stay zero (both frames), no shear angle
    assert np.abs(st[:, 0, [1, 2, 3, 4, 5]]).max() <= 1e-12 * law.C11
    assert np.abs(g).max() == 0.0
    # S11 closed form J U⁻¹ N U⁻¹ (= N11/λ here), S22 = S12 = 0
    for k in (0, M // 3, M - 1):
        F = path[k + 1]
        N = np.diag([n11[k], 0.0])
        np.testing.assert_allclose(S[k, 0], voigt(S_from_N(F[:2], N)), rtol=1e-12,
                                   atol=1e-12 * law.C11)
        assert S[k, 0, 0] == pytest.approx(law.C11 * math.log(lam[k + 1]) / lam[k + 1], rel=1e-5)


# --------------------------------------------------------------------------------------------
# 3. Small shear
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kinematics", ["pure", "simple"])
@pytest.mark.parametrize("c12", [0.1, "G1151"])
def test_small_shear(kinematics, c12):
    """Total GN shear resultant N12 = C12(0) γ for small γ, pure and simple shear.

    Constant C12: exact up to O(γ²) → rel 1e-8 at γ = 1e-5. G1151: the kernel evaluates C12 at
    the midpoint angle γ/2 (slope −0.83 on 0.088), a 4.7γ relative deviation → rel 1e-4.
    """
    gam = 1e-5
    coeffs = [c12] if c12 == 0.1 else G1151_C12
    law = law_poly(coeffs=coeffs)
    if kinematics == "pure":
        F1 = pure_shear_F(gam)
    else:  # simple shear x1 += tan γ · X2: fibre angle 90° − γ, rotation γ/2
        F1 = E3.copy()
        F1[0, 1] = math.tan(gam)
    a1, a2 = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])
    st, S, g, _ = run_path([E3, F1], a1[0], a2[0], law)
    N, stretches, _ = material.fibre_frame_resultants(F1[None], a1, a2, st[-1])
    # N from the state by hand: frames at γ → N12 ≈ [N]_g12 + [N]_h12
    assert g[-1, 0] == pytest.approx(gam, rel=1e-9)
    rtol = 1e-8 if c12 == 0.1 else 1e-4
    expect = coeffs[0] * gam
    if kinematics == "simple":
        # the weft is stretched, ΔE22 = tan²γ/2 at the midpoint stretch λ̄2² = 1 + tan²γ/4:
        # [N]_h22 = C22 (tan²γ/2)/(1 + tan²γ/4) ≈ 4e-7 N/mm, whose GN 12 part f2x f2y ≈ γ/2
        # adds ≈ 2e-6 of C12 γ for C22/C12 = 8e4 (f2 = U a2/|U a2| with U from scipy)
        t = math.tan(gam)
        nh22 = law.C22 * (t * t / 2) / (1 + t * t / 4)
        assert st[-1, 0, 4] == pytest.approx(nh22, rel=1e-6)
        U, _ = stretch_2x2(F1)
        f2 = U @ a2[0] / np.linalg.norm(U @ a2[0])
        expect += nh22 * f2[0] * f2[1]
    assert N[0, 0, 1] == pytest.approx(expect, rel=rtol)
    assert st[-1, 0, 2] + st[-1, 0, 5] == pytest.approx(coeffs[0] * gam, rel=rtol)
    # the warp keeps its length in both kinematics (ΔE11 = 0): no warp tension at all
    assert abs(st[-1, 0, 0]) <= 1e-12 * law.C11 * gam
    # S is its closed form
    np.testing.assert_allclose(S[-1, 0], voigt(S_from_N(F1, N[0])), rtol=1e-10,
                               atol=1e-12 * abs(N[0, 0, 1]) + 1e-14 * law.C11 * gam ** 2)


# --------------------------------------------------------------------------------------------
# 4. Large pure shear
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["polynomial", "table"])
@pytest.mark.parametrize("orientation", ["a_axes", "diagonal"])
def test_large_pure_shear(kind, orientation):
    """Pure shear with inextensible yarns to 50° in 1000 steps.

    [N]_g12 = [N]_h12 = ½∫₀^γ C12 (1e-5 relative), fibre components 0, shear-angle output = γ,
    and the work per reference area Σ ½(Sₙ + Sₙ₊₁):ΔE = shear_energy(γ) = ∫ cos γ ∫ C12
    (1e-4 relative).

    ``a_axes``: a1 = e1, a2 = e2, F = [[cos γ/2, sin γ/2], [sin γ/2, cos γ/2], [0, 0]].
    ``diagonal``: the same picture frame with the yarns at ∓45° in the reference,
    a1 = (1, −1)/√2, a2 = (1, 1)/√2, and the current yarns at ∓(45° − γ/2) about the pulled
    diagonal (1, 0): F = B(γ) B(0)⁻¹ with B(γ) = [x1 x2] the current unit yarn vectors.
    """
    if kind == "polynomial":
        law = law_poly()
        c12 = ref.c12_polynomial(G1151_C12)
    else:
        law = law_table()
        c12 = ref.c12_table(TABLE_C12)
    M, g_end = 1000, math.radians(50.0)
    gams = np.linspace(0.0, g_end, M + 1)
    if orientation == "a_axes":
        a1, a2 = np.array([1.0, 0.0]), np.array([0.0, 1.0])
        path = np.array([pure_shear_F(x) for x in gams])
    else:
        a1 = np.array([1.0, -1.0]) / math.sqrt(2)
        a2 = np.array([1.0, 1.0]) / math.sqrt(2)
        B0 = np.column_stack([a1, a2])

        def F_of(x):
            phi = math.pi / 4 - x / 2
            B = np.array([[math.cos(phi), math.cos(phi)], [-math.sin(phi), math.sin(phi)]])
            F = np.zeros((3, 2))
            F[:2] = B @ np.linalg.inv(B0)
            return F
        path = np.array([F_of(x) for x in gams])
    # the kinematics are what they claim: unit yarns, angle 90° − γ between them
    x1 = path @ a1
    x2 = path @ a2
    np.testing.assert_allclose(np.linalg.norm(x1, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(x2, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.arcsin(np.einsum("ki,ki->k", x1, x2)), gams, atol=1e-13)

    st, S, g, _ = run_path(path, a1, a2, law)
    half = 0.5 * c12.antiderivative(gams[1:])
    np.testing.assert_allclose(st[:, 0, 2], half, rtol=1e-5)
    np.testing.assert_allclose(st[:, 0, 5], half, rtol=1e-5)
    assert np.abs(st[:, 0, [0, 1, 3, 4]]).max() <= 1e-12 * law.C11
    np.testing.assert_allclose(g[:, 0], gams[1:], rtol=0, atol=1e-13)
    # GN resultant N12 = cos γ (ng12 + nh12) for a_axes (U = F, frames at ±γ/2)
    if orientation == "a_axes":
        N, _, _ = material.fibre_frame_resultants(path[-1][None], a1[None], a2[None], st[-1])
        assert N[0, 0, 1] == pytest.approx(math.cos(g_end) * 2 * half[-1], rel=1e-5)
    # work per reference area: Σ S_{n+½}:ΔE with S_{n+½} = ½(Sₙ + Sₙ₊₁), S₀ = 0
    C = np.einsum("kia,kib->kab", path, path)
    E = 0.5 * (C - np.eye(2))
    dE = np.diff(E, axis=0)
    Sfull = np.concatenate([np.zeros((1, 3)), S[:, 0]])
    Smid = 0.5 * (Sfull[1:] + Sfull[:-1])
    dW = Smid[:, 0] * dE[:, 0, 0] + Smid[:, 1] * dE[:, 1, 1] + 2 * Smid[:, 2] * dE[:, 0, 1]
    W = np.cumsum(dW)
    for k in (M // 4, M // 2, M - 1):
        assert W[k] == pytest.approx(ref.shear_energy(gams[k + 1], c12), rel=1e-4)
    # S itself: the conjugate of the torque, S:dE/dγ = T(γ) = cos γ ∫C12
    dEdg = np.gradient(E, gams, axis=0, edge_order=2)
    T = (S[:, 0, 0] * dEdg[1:, 0, 0] + S[:, 0, 1] * dEdg[1:, 1, 1]
         + 2 * S[:, 0, 2] * dEdg[1:, 0, 1])
    np.testing.assert_allclose(T[M // 2:], ref.shear_torque(gams[1:], c12)[M // 2:], rtol=1e-5)


# --------------------------------------------------------------------------------------------
# 5. Warp/weft symmetry
# --------------------------------------------------------------------------------------------

P2 = np.array([[0.0, 1.0], [1.0, 0.0]])
P3 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("C22", [1.0e4, 6.0e3])
def test_mirror_warp_at_90_degrees(C22):
    """Warp at 0° (a1 = e1, a2 = e2) under F, and warp at 90° / weft at 0° (a1 = e2, a2 = e1,
    the roles of the axes swapped) under the mirrored deformation F' = P₃ F P (P swaps X1 and
    X2, P₃ swaps x1 and x2): mirrored resultants N' = P N P, S' = P S P (S'11 = S22, S'22 = S11,
    S'12 = S12), same fibre components, shear frame components with the opposite sign (the
    mirror reverses the sense of rotation), the same shear angle. Holds for C11 = C22 and,
    since each family keeps its own stiffness under the mirror, also for C11 ≠ C22."""
    rng = np.random.default_rng(5)
    law = law_poly(C11=1.0e4, C22=C22)
    path = random_path(rng, K=6)
    mpath = np.array([P3 @ F @ P2 for F in path])
    st, S, g, _ = run_path(path, [1.0, 0.0], [0.0, 1.0], law)
    stm, Sm, gm, _ = run_path(mpath, [0.0, 1.0], [1.0, 0.0], law)
    tol = 1e-12 * np.abs(S).max()
    np.testing.assert_allclose(Sm[:, 0, 0], S[:, 0, 1], rtol=1e-12, atol=tol)
    np.testing.assert_allclose(Sm[:, 0, 1], S[:, 0, 0], rtol=1e-12, atol=tol)
    np.testing.assert_allclose(Sm[:, 0, 2], S[:, 0, 2], rtol=1e-12, atol=tol)
    sign = np.array([1, 1, -1, 1, 1, -1])
    np.testing.assert_allclose(stm, st * sign, rtol=1e-12, atol=1e-12 * np.abs(st).max())
    np.testing.assert_allclose(gm, g, atol=1e-14)
    N, _, _ = material.fibre_frame_resultants(path[-1][None], np.array([[1.0, 0]]),
                                              np.array([[0.0, 1]]), st[-1])
    Nm, _, _ = material.fibre_frame_resultants(mpath[-1][None], np.array([[0.0, 1]]),
                                               np.array([[1.0, 0]]), stm[-1])
    np.testing.assert_allclose(Nm[0], P2 @ N[0] @ P2, rtol=1e-12, atol=1e-12 * np.abs(N).max())
    assert abs(S[-1, 0, 0] - S[-1, 0, 1]) > 1e-2 * np.abs(S).max()  # the mirror is not trivial


def test_swap_warp_and_weft_roles():
    """Same deformation, warp along e1 (a1 = e1, a2 = e2) vs warp along e2 (a1 = e2,
    a2 = −e1): with C11 = C22 the fabric is the same set of yarns, so S is identical and the
    frame components are exchanged ([N]_g ↔ [N]_h with 11 ↔ 22 and the shear sign flipped);
    with C11 ≠ C22 S differs (the test can fail)."""
    rng = np.random.default_rng(9)
    path = random_path(rng, K=6)
    law = law_poly(C11=9.0e3, C22=9.0e3)
    st, S, g, _ = run_path(path, [1.0, 0.0], [0.0, 1.0], law)
    sts, Ss, gs, _ = run_path(path, [0.0, 1.0], [-1.0, 0.0], law)
    np.testing.assert_allclose(Ss, S, rtol=1e-12, atol=1e-12 * np.abs(S).max())
    swapped = np.stack([st[..., 4], st[..., 3], -st[..., 5], st[..., 1], st[..., 0], -st[..., 2]],
                       axis=-1)
    np.testing.assert_allclose(sts, swapped, rtol=1e-12, atol=1e-12 * np.abs(st).max())
    np.testing.assert_allclose(gs, -g, atol=1e-14)
    law2 = law_poly(C11=9.0e3, C22=3.0e3)
    _, S2, _, _ = run_path(path, [1.0, 0.0], [0.0, 1.0], law2)
    _, S2s, _, _ = run_path(path, [0.0, 1.0], [-1.0, 0.0], law2)
    assert rel_err(S2s, S2) > 1e-2


# --------------------------------------------------------------------------------------------
# 6. Rotated fibre axes
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("theta_deg", [30.0, 45.0, -60.0, 123.0])
def test_rotated_ply_same_frame_components(theta_deg):
    """Ply at warp angle θ (a1 = (cos θ, sin θ), a2 = (−sin θ, cos θ)) under
    F_θ = R₃(θ) F R(θ)ᵀ (R₃ about the ply normal) gives the 0° ply's frame components and shear
    angles to round-off and S_θ = R S Rᵀ."""
    th = math.radians(theta_deg)
    c, s = math.cos(th), math.sin(th)
    R = np.array([[c, -s], [s, c]])
    R3 = np.eye(3)
    R3[:2, :2] = R
    rng = np.random.default_rng(3)
    law = law_table()
    path = random_path(rng, K=6)
    rpath = np.array([R3 @ F @ R.T for F in path])
    st, S, g, _ = run_path(path, [1.0, 0.0], [0.0, 1.0], law)
    str_, Sr, gr, _ = run_path(rpath, [c, s], [-s, c], law)
    np.testing.assert_allclose(str_, st, rtol=1e-12, atol=1e-12 * np.abs(st).max())
    np.testing.assert_allclose(gr, g, atol=1e-14)
    for k in range(S.shape[0]):
        np.testing.assert_allclose(tensor(Sr[k, 0]), R @ tensor(S[k, 0]) @ R.T, rtol=1e-12,
                                   atol=1e-12 * np.abs(S).max())
    assert abs(g[-1, 0]) > 0.02 and np.abs(st[-1, 0, [0, 4]]).min() > 100


# --------------------------------------------------------------------------------------------
# 7. C12 evaluation
# --------------------------------------------------------------------------------------------

def test_c12_value_polynomial():
    data = np.asarray(G1151_C12, dtype=float)
    gs = np.concatenate([[0.0, 1e-12], np.linspace(0.0, 1.6, 97), [2.5]])
    ref_p = ref.c12_polynomial(G1151_C12)
    for x in gs:
        v = material.c12_value(float(x), material.C12_POLYNOMIAL, data)
        assert v == pytest.approx(float(np.polynomial.polynomial.polyval(x, data)), rel=1e-13,
                                  abs=1e-15)
        assert v == pytest.approx(float(ref_p(x)), rel=1e-13, abs=1e-15)
    assert material.c12_value(0.0, material.C12_POLYNOMIAL, data) == 0.088
    # FabricLaw.c12 (numpy path) is even in γ and agrees
    law = law_poly()
    np.testing.assert_allclose(law.c12(-gs), ref_p(gs), rtol=1e-13)


@pytest.mark.parametrize("table", [TABLE_C12, [[0.1, 0.5], [0.4, 0.2], [0.6, 0.9]],
                                   [[0.2, 0.7]]])
def test_c12_value_table(table):
    """Linear interpolation, nodes exactly, held constant below the first and beyond the last
    point (numpy.interp clamps the same way)."""
    tab = np.asarray(table, dtype=float)
    law = law_table(table=tab)
    data = law.c12_data
    gs = np.concatenate([[0.0, 1e-9, 2.0, 10.0], tab[:, 0], np.linspace(0.0, 1.0, 101),
                         tab[:, 0] + 1e-7, tab[:, 0] - 1e-7])
    gs = gs[gs >= 0.0]
    ref_t = ref.c12_table(table)
    for x in gs:
        v = material.c12_value(float(x), material.C12_TABLE, data)
        assert v == pytest.approx(float(np.interp(x, tab[:, 0], tab[:, 1])), rel=1e-13, abs=1e-15)
        assert v == pytest.approx(float(ref_t(x)), rel=1e-13, abs=1e-15)
    assert material.c12_value(0.0, material.C12_TABLE, data) == tab[0, 1]
    assert material.c12_value(99.0, material.C12_TABLE, data) == tab[-1, 1]
    np.testing.assert_allclose(law.c12(-gs), ref_t(gs), rtol=1e-13)


# --------------------------------------------------------------------------------------------
# 8. Compression factor
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("family", [0, 1])
def test_compression_factor(family):
    """compression_factor = 0.1: compressing a yarn to λ = 0.8 gives 0.1·C ln λ, returning to
    λ = 1 unloads to 0 along the same soft branch, stretching on to λ = 1.2 gives C ln 1.2
    (tension unchanged); the other yarn and the shear stay free. With factor 1 the compression
    branch is C ln λ (the test can fail)."""
    M = 400
    lam = np.concatenate([np.linspace(1.0, 0.8, M + 1), np.linspace(0.8, 1.0, M + 1)[1:],
                          np.linspace(1.0, 1.2, M + 1)[1:]])
    path = np.repeat(E3[None], lam.size, axis=0)
    path[:, family, family] = lam
    comp = 4 if family else 0
    Cff = 8.0e3 if family else 1.0e4
    for cf in (0.1, 1.0):
        law = law_poly(cf=cf)
        st, S, g, _ = run_path(path, [1.0, 0.0], [0.0, 1.0], law)
        n = st[:, 0, comp]
        lm = lam[1:]
        expect = np.where(lm < 1.0, cf, 1.0) * Cff * np.log(lm)
        np.testing.assert_allclose(n, expect, rtol=1e-5, atol=1e-6 * Cff)
        others = [i for i in range(6) if i != comp]
        assert np.abs(st[:, 0, others]).max() <= 1e-12 * Cff
        k08 = M - 1
        assert n[k08] == pytest.approx(cf * Cff * math.log(0.8), rel=1e-5)
        assert n[-1] == pytest.approx(Cff * math.log(1.2), rel=1e-5)


# --------------------------------------------------------------------------------------------
# 9. Shear-angle helper
# --------------------------------------------------------------------------------------------

def test_shear_angle_helper():
    """material.shear_angle(F, a1, a2) = π/2 − arccos(x1·x2 / |x1||x2|), x_α = F a_α, for
    random 3x2 F and arbitrary (not orthogonal, not unit) reference directions; the kernel's
    γ output (from the GN fibre vectors U a_α) is the same number."""
    rng = np.random.default_rng(17)
    n = 200
    F = np.ascontiguousarray(rng.standard_normal((n, 3, 2)) + 1.5 * E3)
    th1 = rng.uniform(-math.pi, math.pi, n)
    th2 = th1 + rng.uniform(0.3, 2.8, n)
    a1 = np.column_stack([np.cos(th1), np.sin(th1)])
    a2 = np.column_stack([np.cos(th2), np.sin(th2)])
    x1 = np.einsum("pia,pa->pi", F, a1)
    x2 = np.einsum("pia,pa->pi", F, a2)
    cosang = np.sum(x1 * x2, axis=1) / (np.linalg.norm(x1, axis=1) * np.linalg.norm(x2, axis=1))
    expect = math.pi / 2 - np.arccos(cosang)
    got = material.shear_angle(F, a1, a2)
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-12)
    assert np.ptp(got) > 1.0  # a wide range of angles, both signs
    assert got.min() < -0.3 and got.max() > 0.3
    # scaling a1, a2 does not change γ
    np.testing.assert_allclose(material.shear_angle(F, 3.0 * a1, 0.5 * a2), expect, atol=1e-12)
    # the kernel's output at the end of a step to F (γ at n+1 from GN fibres)
    law = law_poly()
    state = np.zeros((n, 6))
    S = np.zeros((n, 3))
    g = np.zeros(n)
    Fp = np.ascontiguousarray(np.broadcast_to(E3, (n, 3, 2)))
    material.update_points(Fp, F, a1, a2, state, law.params, law.c12_data, S, g)
    np.testing.assert_allclose(g, expect, rtol=0, atol=1e-12)


def test_arcsin_polynomial():
    """The kernels' asin (a polynomial, so that the law vectorises) against libm's asin: within
    5e-15 relative over [−1, 1] (both branches and the switch at ½), odd, exact at 0 and ±1."""
    x = np.concatenate([np.linspace(-1.0, 1.0, 200001), 0.5 + np.array([-1e-15, 0.0, 1e-15]),
                        np.geomspace(1e-300, 1e-3, 50)])
    got = np.array([material.arcsin(v) for v in x])
    expect = np.arcsin(x)
    rel = np.abs(got - expect) / np.maximum(np.abs(expect), 1e-300)
    assert rel.max() <= 5e-15, rel.max()
    assert np.array_equal(np.array([material.arcsin(-v) for v in x]), -got)
    assert material.arcsin(0.0) == 0.0
    assert material.arcsin(1.0) == pytest.approx(math.pi / 2, rel=1e-16, abs=0)
