"""Checks of the independent references themselves (tests/references.py), no solver involved."""

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import references as ref  # noqa: E402

G1151_C12 = [0.088, -0.83, 2.92, -4.01, 2.03]


# --- 1. shear law -----------------------------------------------------------------------------

def test_c12_polynomial_and_torque():
    c12 = ref.c12_polynomial(G1151_C12)
    assert c12(0.0) == pytest.approx(0.088)
    assert c12(-0.3) == pytest.approx(c12(0.3))
    # exact antiderivative against a fine table and against plain quadrature (no antiderivative),
    # torque odd and small-angle limit C12(0) γ
    grid = np.linspace(0, 1.2, 20001)
    table = ref.c12_table(np.column_stack([grid, c12(grid)]))
    plain = lambda g: c12(g)  # noqa: E731
    for g in (0.1, 0.5, 1.0):
        assert ref.shear_torque(g, c12) == pytest.approx(ref.shear_torque(g, table), rel=1e-6)
        assert ref.shear_torque(g, c12) == pytest.approx(ref.shear_torque(g, plain), rel=1e-10)
        assert ref.shear_torque(-g, c12) == pytest.approx(-ref.shear_torque(g, c12))
    assert ref.shear_torque(1e-6, c12) == pytest.approx(0.088e-6, rel=1e-4)
    assert ref.shear_torque(0.2, 0.1) == pytest.approx(0.1 * 0.2 * math.cos(0.2))


# --- 2. bias extension ------------------------------------------------------------------------

def test_bias_extension_gamma():
    assert ref.bias_extension_gamma_A(0.0, 150.0, 50.0) == pytest.approx(0.0, abs=1e-14)
    # γ_A = 90° at d = (√2 − 1) L0
    assert ref.bias_extension_gamma_A((math.sqrt(2) - 1) * 100.0, 150.0, 50.0) \
        == pytest.approx(math.pi / 2)
    # docs/verification.md values for 150×50 mm
    assert math.degrees(ref.bias_extension_gamma_A(10.0, 150.0, 50.0)) == pytest.approx(12.1, abs=0.05)
    assert math.degrees(ref.bias_extension_gamma_A(20.0, 150.0, 50.0)) == pytest.approx(26.1, abs=0.05)
    # analytic dγ/dd against a central difference
    h = 1e-5
    fd = (ref.bias_extension_gamma_A(10 + h, 150, 50) - ref.bias_extension_gamma_A(10 - h, 150, 50)) / (2 * h)
    assert ref.bias_extension_dgamma_A(10.0, 150.0, 50.0) == pytest.approx(fd, rel=1e-8)


@pytest.mark.parametrize("c12", [0.1, ref.c12_polynomial(G1151_C12)])
@pytest.mark.parametrize("d", [5.0, 10.0, 20.0, 30.0])
def test_bias_extension_energy_derivative_is_force(c12, d):
    dE, F, rel = ref.bias_extension_selfcheck(d, 150.0, 50.0, c12)
    assert F > 0
    assert rel < 1e-6


def test_bias_extension_force_scales_with_c12():
    F1 = ref.bias_extension_force(10.0, 150.0, 50.0, 0.1)
    F2 = ref.bias_extension_force(10.0, 150.0, 50.0, 0.01)
    assert F1 == pytest.approx(10 * F2, rel=1e-12)
    assert F1 == pytest.approx(2.0414, abs=1e-4)  # three-zone value, constant G = 0.1 N/mm


# --- 3. picture frame -------------------------------------------------------------------------

@pytest.mark.parametrize("gamma_deg", [0.0, 10.0, 35.0, 60.0, -20.0])
def test_picture_frame_affine(gamma_deg):
    g = math.radians(gamma_deg)
    A = ref.picture_frame_affine(g)
    a1, a2 = A[:, 0], A[:, 1]
    assert np.linalg.norm(a1) == pytest.approx(1.0)
    assert np.linalg.norm(a2) == pytest.approx(1.0)
    assert math.degrees(math.acos(a1 @ a2)) == pytest.approx(90.0 - gamma_deg)
    diag = np.array([1.0, 1.0]) / math.sqrt(2)
    half = math.radians(45.0 - gamma_deg / 2)
    assert math.acos(a1 @ diag) == pytest.approx(half, abs=1e-12)
    assert math.acos(a2 @ diag) == pytest.approx(half, abs=1e-12)
    def cross2(u, v):  # z-component of u × v (2D np.cross is deprecated in NumPy 2)
        return u[0] * v[1] - u[1] * v[0]

    assert cross2(diag, a1) < 1e-15 and cross2(diag, a2) > -1e-15  # a1 below, a2 above
    assert np.linalg.det(A) == pytest.approx(math.cos(g))


def test_picture_frame_angles_roundtrip():
    L = 100.0
    th0, g0 = ref.picture_frame_angles(0.0, L)
    assert th0 == pytest.approx(math.pi / 4) and g0 == pytest.approx(0.0, abs=1e-12)
    for gdeg in (5.0, 30.0, 55.0):
        g = math.radians(gdeg)
        d = ref.picture_frame_displacement(g, L)
        assert ref.picture_frame_gamma(d, L) == pytest.approx(g)
        # the affine map stretches the pulled diagonal by exactly d
        A = ref.picture_frame_affine(g)
        assert np.linalg.norm(A @ np.array([L, L])) - math.sqrt(2) * L == pytest.approx(d)
    # energy method: F_s = L ∫ C12 for the §3 law
    F, Fs = ref.picture_frame_force(ref.picture_frame_displacement(0.3, L), L, 0.1)
    assert Fs == pytest.approx(L * 0.1 * 0.3)


def test_rotation_3d():
    Q = ref.rotation_3d([1.0, 2.0, 3.0], 0.7)
    assert Q.T @ Q == pytest.approx(np.eye(3))
    assert np.linalg.det(Q) == pytest.approx(1.0)
    assert ref.rotation_3d([0, 0, 1], math.pi / 2) @ np.array([1.0, 0, 0]) \
        == pytest.approx(np.array([0.0, 1.0, 0.0]))


# --- 4. heavy elastica ------------------------------------------------------------------------

@pytest.mark.parametrize("kappa", sorted(ref.ELASTICA_TABLE))
def test_heavy_elastica_table(kappa):
    r = ref.heavy_elastica(1.0, kappa)
    assert r["delta_over_L"] == pytest.approx(ref.ELASTICA_TABLE[kappa], rel=1e-4)
    assert r["z"][-1] < 0 and np.all(r["theta"] >= -1e-12)  # gravity bends it down (z up)
    # scaling: same κ with another length gives the same δ/L
    L = 150.0
    r2 = ref.heavy_elastica(L, kappa / L ** 3)
    assert -r2["z"][-1] / L == pytest.approx(r["delta_over_L"], rel=1e-7)


def test_heavy_elastica_small_load_is_linear():
    assert ref.elastica_tip_deflection(1e-3) == pytest.approx(1e-3 / 8, rel=1e-3)


def test_peirce_angle():
    assert ref.peirce_chord_angle(8.0) == pytest.approx(41.5, abs=0.05)
    assert ref.peirce_kappa(41.5) == pytest.approx(8.00, abs=0.01)


# --- 5. roll-up -------------------------------------------------------------------------------

def test_rollup():
    L, D = 10.0, 2.5
    x, z = ref.rollup_tip(L, D, 2 * math.pi * D / L)
    assert abs(x) < 1e-12 and abs(z) < 1e-12
    x, z = ref.rollup_tip(L, D, math.pi * D / L)  # half circle: tip above the clamp at 2R
    assert x == pytest.approx(0.0, abs=1e-12) and z == pytest.approx(2 * L / math.pi)
    assert ref.rollup_tip(L, D, 0.0) == (L, 0.0)
    x, z = ref.rollup_tip(L, D, 1e-8)
    assert x == pytest.approx(L) and z == pytest.approx(1e-8 * L ** 2 / (2 * D), rel=1e-6)


# --- 6. clamped plate -------------------------------------------------------------------------

def test_clamped_plate_coefficient():
    a = ref.clamped_plate_centre_coefficient()
    assert a == pytest.approx(0.00126532, abs=5e-9)
    assert round(a, 6) == 0.001265
    # converged in the basis size
    assert ref.clamped_plate_centre_coefficient(8) == pytest.approx(a, rel=1e-7)
