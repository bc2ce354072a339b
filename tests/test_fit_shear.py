r"""``fenicsx-drape fit shear``: C12 identified from bias-extension and picture-frame curves.

The curves are synthesised from a known C12 with the closed forms of tests/references.py
(three-zone energy method, picture-frame energy method), written independently of the fit
code. Asserted:

- the torque the fit is built on, T(γ) = cos γ ∫₀^γ C12, is the work conjugate of γ of the
  package's own law (physics/material.py driven through a pure-shear path), polynomial and
  table;
- noise-free curves give back the coefficients (polynomial) or node values (table) to 1e-8;
  a 1 % noisy curve gives C12 to a few per cent over the measured range;
- the picture frame's (d, F) data converted by F_s = F/(2 cos θ) give back C12 likewise;
- a polynomial whose extrapolation goes negative before 60° is refitted positive, and the
  scene accepts it;
- the forward run: the CLI's fitted C12 put in demos/bias_extension.toml (5 mm P1 lattice,
  20 mm pull, yarn tension scaled by 0.1 as in the demo's quick mode) reproduces the input
  curve within 3 % for 3° ≤ γ_A ≤ 26°. The three-zone kinematics overestimate the energy of
  the free-yarn optimum by ≈ 1 % (docs/verification.md), and the 5 mm lattice follows that
  optimum to ≈ 1 %; 3 % is the bias-extension test's tolerance (tests/test_bias_extension.py).
"""

import math
import tomllib

import numpy as np
import pytest

import references as ref
from fenicsx_drape.cli import main
from fenicsx_drape.fit.c12basis import C12Basis
from fenicsx_drape.fit.shear import (BiasExtension, PictureFrame, fit_bias_extension,
                                     fit_picture_frame, shear_torque)
from fenicsx_drape.physics import material
from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import load_scene

H, W = 150.0, 50.0
#: a shear stiffness unlike G1151's (positive on [0, 60°])
C12_TRUE = [0.12, -0.6, 1.6, -1.2, 0.6]
TABLE_TRUE = [[0.0, 0.09], [0.15, 0.04], [0.3, 0.03], [0.45, 0.07], [0.6, 0.2]]


def bias_curve(c12, d_max=25.0, n=80):
    d = np.linspace(0.0, d_max, n)
    return d, ref.bias_extension_force(d, H, W, c12)


# --- the torque of the package's law ---------------------------------------------------------

def pure_shear_F(gamma):
    c, s = math.cos(gamma / 2), math.sin(gamma / 2)
    return np.array([[c, s], [s, c], [0.0, 0.0]])


@pytest.mark.parametrize("kind", ["polynomial", "table"])
def test_torque_is_the_laws_work_conjugate(kind):
    """Drive the fibre-frame law through pure shear to 50° (1000 steps) and compare
    S : dE/dγ with the fit's T(γ) = cos γ ∫₀^γ C12 (1e-5, the law's midpoint-rule accuracy)."""
    if kind == "polynomial":
        law = material.FabricLaw(C11=1e4, C22=1e4, c12_kind=material.C12_POLYNOMIAL,
                                 c12_coeffs=np.array(C12_TRUE))
        basis, params = C12Basis("polynomial", degree=4), np.array(C12_TRUE)
    else:
        tab = np.array(TABLE_TRUE)
        law = material.FabricLaw(C11=1e4, C22=1e4, c12_kind=material.C12_TABLE, c12_table=tab)
        basis, params = C12Basis("table", nodes=tab[:, 0]), tab[:, 1]
    M = 1000
    gams = np.linspace(0.0, math.radians(50.0), M + 1)
    path = np.array([pure_shear_F(g) for g in gams])
    a1, a2 = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])
    state, S, g = np.zeros((1, 6)), np.zeros((1, 3)), np.zeros(1)
    Ss = []
    for k in range(M):
        material.update_points(np.ascontiguousarray(path[k][None]),
                               np.ascontiguousarray(path[k + 1][None]), a1, a2, state,
                               law.params, law.c12_data, S, g)
        Ss.append(S[0].copy())
    Ss = np.array(Ss)
    E = 0.5 * (np.einsum("kia,kib->kab", path, path) - np.eye(2))
    dEdg = np.gradient(E, gams, axis=0, edge_order=2)[1:]
    T_law = Ss[:, 0] * dEdg[:, 0, 0] + Ss[:, 1] * dEdg[:, 1, 1] + 2 * Ss[:, 2] * dEdg[:, 0, 1]
    T_fit = shear_torque(gams[1:], basis, params)
    np.testing.assert_allclose(T_law[M // 10:], T_fit[M // 10:], rtol=1e-5)


# --- recovery from synthetic curves ----------------------------------------------------------

def test_bias_extension_recovers_polynomial():
    d, F = bias_curve(ref.c12_polynomial(C12_TRUE))
    fit = fit_bias_extension(d, F, H, W, C12Basis("polynomial", degree=4))
    np.testing.assert_allclose(fit.params, C12_TRUE, rtol=0, atol=1e-8 * max(map(abs, C12_TRUE)))
    assert fit.relative_rms < 1e-10 and not fit.constrained


def test_bias_extension_recovers_table():
    tab = np.array(TABLE_TRUE)
    d, F = bias_curve(ref.c12_table(TABLE_TRUE), d_max=30.0)      # γ_A to 43.6° > last node
    fit = fit_bias_extension(d, F, H, W, C12Basis("table", nodes=tab[:, 0]))
    np.testing.assert_allclose(fit.params, tab[:, 1], rtol=0, atol=1e-8)


def test_bias_extension_noisy_curve():
    """1 % multiplicative noise: C12 within 5 % of the truth for 5° ≤ γ ≤ 30°, the force
    residual at the noise level."""
    d, F = bias_curve(ref.c12_polynomial(C12_TRUE))
    rng = np.random.default_rng(7)
    noisy = F * (1.0 + 0.01 * rng.standard_normal(F.size))
    fit = fit_bias_extension(d, noisy, H, W, C12Basis("polynomial", degree=4))
    g = np.radians(np.linspace(5.0, 30.0, 26))
    truth = np.polynomial.polynomial.polyval(g, C12_TRUE)
    assert np.max(np.abs(fit.c12(g) / truth - 1.0)) < 0.05
    assert fit.rms < 1.5 * 0.01 * np.sqrt(np.mean(F ** 2))


def test_bias_extension_max_shear_window():
    d, F = bias_curve(ref.c12_polynomial(C12_TRUE), d_max=30.0)
    fit = fit_bias_extension(d, F, H, W, C12Basis("polynomial", degree=4), max_shear_deg=30.0)
    assert np.degrees(fit.gamma.max()) <= 30.0 and fit.y.size < d.size
    np.testing.assert_allclose(fit.params, C12_TRUE, atol=1e-7)


def test_picture_frame_from_displacement_and_force():
    L = 200.0
    gam = np.linspace(0.0, math.radians(55.0), 50)
    d = ref.picture_frame_displacement(gam, L)
    F, Fs_ref = ref.picture_frame_force(d, L, ref.c12_polynomial(C12_TRUE))
    g, Fs = PictureFrame(L).shear_force(d, F)
    np.testing.assert_allclose(g, gam, atol=1e-12)
    np.testing.assert_allclose(Fs, Fs_ref, rtol=1e-12)
    fit = fit_picture_frame(g, Fs, L, C12Basis("polynomial", degree=4))
    np.testing.assert_allclose(fit.params, C12_TRUE, atol=1e-8)


def test_picture_frame_table():
    L, tab = 150.0, np.array(TABLE_TRUE)
    gam = np.linspace(0.0, 0.8, 60)
    _, Fs = ref.picture_frame_force(ref.picture_frame_displacement(gam, L), L,
                                    ref.c12_table(TABLE_TRUE))
    fit = fit_picture_frame(gam, Fs, L, C12Basis("table", nodes=tab[:, 0]))
    np.testing.assert_allclose(fit.params, tab[:, 1], atol=1e-8)


def test_negative_extrapolation_is_refitted_positive():
    """C12 = 0.1 − 0.35 γ² is positive to 25° (the data) and negative from 31°: the plain
    degree-2 fit reproduces it, breaking C12 > 0 on [0, 60°]; the constrained fit stays
    positive there, still follows the data, and the scene accepts its line."""
    true = [0.1, 0.0, -0.35]
    d, F = bias_curve(ref.c12_polynomial(true), d_max=18.0)
    assert np.degrees(BiasExtension(H, W).gamma(18.0)) < 25.0
    fit = fit_bias_extension(d, F, H, W, C12Basis("polynomial", degree=2))
    assert fit.constrained
    assert np.min(fit.c12(np.linspace(0.0, math.pi / 3, 601))) > 0.0
    assert fit.relative_rms < 0.05
    value = fit.toml_lines().split("C12 = ")[1].strip()
    scene = load_scene("demos/bias_extension.toml", [f"material.G1151.C12={value}"])
    np.testing.assert_allclose(scene.materials["G1151"].C12_polynomial, fit.params, rtol=1e-5)


def test_toml_lines_read_back_by_the_scene():
    tab = np.array(TABLE_TRUE)
    d, F = bias_curve(ref.c12_table(TABLE_TRUE), d_max=30.0)
    fit = fit_bias_extension(d, F, H, W, C12Basis("table", nodes=tab[:, 0]))
    c12 = tomllib.loads(fit.toml_lines())["C12"]
    scene = load_scene("demos/bias_extension.toml", [f"material.G1151.C12={_inline(c12)}"])
    np.testing.assert_allclose(scene.materials["G1151"].C12_table, tab, atol=1e-6)


def _inline(c12):
    """A parsed C12 value back as an inline TOML value."""
    if isinstance(c12, dict):
        return "{ table = " + str(c12["table"]) + " }"
    return str(c12)


# --- the command line and the forward run ----------------------------------------------------

def write_curve(path, d, F):
    path.write_text("# synthetic bias-extension curve\ndisplacement [mm],force [N]\n"
                    + "".join(f"{a:.6f},{b:.8f}\n" for a, b in zip(d, F)))


def test_cli_fit_then_forward_run_reproduces_the_curve(tmp_path):
    d_end = 20.0
    d, F = bias_curve(ref.c12_polynomial(C12_TRUE), d_max=d_end, n=60)
    csv = tmp_path / "curve.csv"
    write_curve(csv, d, F)
    rc = main(["fit", "shear", "--bias-extension", str(csv), "--length", str(H),
               "--width", str(W), "--degree", "4", "--output", str(tmp_path), "--quiet"])
    assert rc == 0
    for suffix in ("toml", "json", "png"):
        assert (tmp_path / f"curve_fit.{suffix}").stat().st_size > 0
    c12 = tomllib.loads((tmp_path / "curve_fit.toml").read_text())["C12"]
    np.testing.assert_allclose(c12, C12_TRUE, rtol=1e-4, atol=1e-5)

    res = run_scene("demos/bias_extension.toml", overrides=[
        f"material.G1151.C12={c12}", "ply.0.mesh.size=5.0",
        f"clamp.moving.displacement=[{d_end}, 0.0, 0.0]", "solver.end_time=0.1",
        "solver.tension_stiffness_scaling=0.1", "solver.history_points=80",
        "solver.progress_interval=0.0", "output.frames=0"],
        output=tmp_path / "run", log=lambda *a, **k: None)
    h = res["history"]
    d_run = np.array([u[0] for u in h["clamp_displacement"]["moving"]])
    f_run = 0.5 * (np.array([r[0] for r in h["reactions"]["moving"]])
                   - np.array([r[0] for r in h["reactions"]["fixed"]]))
    gA = np.degrees(BiasExtension(H, W).gamma(d_run))
    sel = (gA >= 3.0) & (gA <= 26.0)
    assert sel.sum() > 30
    ratio = f_run[sel] / np.interp(d_run[sel], d, F)
    print("gamma_A", np.round(gA[sel][::8], 1), "\nF_run/F_input", np.round(ratio[::8], 4))
    assert np.all(np.abs(ratio - 1.0) < 0.03), f"worst {np.abs(ratio - 1).max():.4f}"
