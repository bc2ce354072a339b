"""Bending forms (fenicsx_drape/physics/bending.py, docs/method.md §4b): clamped plate, kink angle, objectivity.

The reference coefficient is computed independently (tests/references.py, Ritz solution).
Serial; about 15 s warm, most of it FFCx compilation when the JIT cache is cold.
"""

import math
import os
import sys

import numpy as np
import pytest
import ufl
from dolfinx import fem

from fenicsx_drape.physics import bending

from fenicsx_drape import compat

from fenicsx_drape.model import plies
from fenicsx_drape.physics.loads import rotation_matrix

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plate import flat_ply, plate_deflection  # noqa: E402
from references import clamped_plate_centre_coefficient  # noqa: E402


@pytest.fixture(scope="module")
def plate_reference():
    ref = clamped_plate_centre_coefficient()
    assert ref == pytest.approx(0.00126532, rel=1e-5)
    return ref


def test_clamped_plate_unstructured(plate_reference):
    """Incomplete C0-IP, α = 8, h_F = edge length, gmsh frontal-Delaunay h = 1/16: measured
    −4.6e-3 (−1.7e-2 at 1/8, −1.2e-3 at 1/32: O(h²))."""
    p, c = plies.unstructured_mesh((1.0, 1.0), (0.0, 0.0), 1.0 / 16)
    w, info = plate_deflection(p, c)
    err = (w - plate_reference) / plate_reference
    assert abs(err) < 1e-2, f"centre deflection error {err:+.3e}"
    # the incomplete form is non-symmetric (a few %), by design
    assert 1e-3 < info["asymmetry"] < 0.2


def test_clamped_plate_lattice_rate(plate_reference):
    """Aligned right-triangle lattice h = 1/8, 1/16, 1/32: errors −8.2e-2, −2.4e-2, −6.5e-3."""
    errs = []
    for n in (8, 16, 32):
        p, c = plies.aligned_lattice((1.0, 1.0), (0.0, 0.0), 0.0, 1.0 / n)
        w, _ = plate_deflection(p, c)
        errs.append((w - plate_reference) / plate_reference)
    rates = [math.log2(abs(errs[k] / errs[k + 1])) for k in range(2)]
    assert abs(errs[-1]) < 1e-2, errs
    assert min(rates) > 1.6, (errs, rates)


def _strip(h, L=2.0, W=0.5):
    p, c = plies.unstructured_mesh((L, W), (0.0, 0.0), h)
    return flat_ply(p, c)


def _cell_curvature(x, msh):
    pts, _ = compat.quadrature_rule(2)
    nc = compat.num_owned_cells(msh)
    vals = compat.eval_expression(bending.curvature(x), pts, msh, np.arange(nc, dtype=np.int32))
    return vals.reshape(nc, pts.shape[0], 2, 2)


def test_fold_kink_angle_sign():
    """A 100° fold along X1 = 0.5 of a lattice: θ = −100° on the fold facets (the sign of
    [[∂w/∂ν]], independent of the '+'/'−' choice), zero elsewhere, κ = 0 in every cell."""
    phi = math.radians(100.0)
    W = 0.5
    p, c = plies.aligned_lattice((1.0, W), (0.0, 0.0), 0.0, 0.125)
    ply = flat_ply(p, c)

    def fold(X):
        s = np.maximum(X[0] - 0.5, 0.0)
        return np.vstack([np.minimum(X[0], 0.5) + s * math.cos(phi), X[1], s * math.sin(phi)])

    ply.x_fn.interpolate(fold)
    theta = bending.kink_angle(ply.x_fn)
    dS = ufl.dS(domain=ply.msh, metadata={"quadrature_degree": 2})
    total = fem.assemble_scalar(fem.form(theta * dS))
    sq = fem.assemble_scalar(fem.form(theta ** 2 * dS))
    assert total == pytest.approx(-phi * W, rel=1e-12)
    assert sq == pytest.approx(phi ** 2 * W, rel=1e-12)       # nothing off the fold line
    assert np.abs(_cell_curvature(ply.x_fn, ply.msh)).max() < 1e-10


def test_cylinder_curvature_and_rigid_rotation():
    """x = cylinder of radius R: κ11 → 1/R, κ12, κ22 → 0, kinks → 0; after a rigid motion
    κ and θ are unchanged and the bending force rotates with it (to round-off)."""
    R = 1.0
    ply = _strip(0.1)
    x, msh, V = ply.x_fn, ply.msh, ply.V
    x.interpolate(lambda X: np.vstack([R * np.sin(X[0] / R), X[1], R * (1 - np.cos(X[0] / R))]))
    k0 = _cell_curvature(x, msh)
    assert np.abs(k0[..., 0, 0] - 1.0 / R).max() < 2e-3
    assert np.abs(k0[..., 0, 1]).max() < 1e-3 and np.abs(k0[..., 1, 1]).max() < 1e-3

    theta = bending.kink_angle(x)
    dS = ufl.dS(domain=msh, metadata={"quadrature_degree": 2})
    Q0 = compat.dg0_space(msh)
    q = ufl.TestFunction(Q0)
    f_theta = fem.form(theta * (q("+") + q("-")) * dS)   # Σ over a cell's facets of ∫ θ
    f_theta2 = fem.form(theta ** 2 * dS)
    length = fem.assemble_scalar(fem.form(1.0 * dS))

    def kinks():
        b = fem.Function(Q0)
        fem.assemble_vector(b.x.array, f_theta)
        return b.x.array.copy(), fem.assemble_scalar(f_theta2)

    t0, t0sq = kinks()
    assert math.sqrt(t0sq / length) < 1e-4

    # the full nonlinear virtual work with quadrature-space M_ref and a DG1 facet moment
    rng = np.random.default_rng(1)
    Mq = fem.Function(compat.quadrature_space(msh, 2, 3))
    Mq.x.array[:] = rng.standard_normal(Mq.x.array.size)
    fm = bending.FacetMoment(msh, degree=1)
    fm.set(rng.standard_normal((compat.num_owned_cells(msh) * 3, 3)))
    n_hat = fem.Constant(msh, np.array([0.0, 0.0, 1.0]))
    tags = bending.facet_tags(msh, compat.exterior_facets(msh))
    v = ufl.TestFunction(V)
    form = fem.form(bending.bending_virtual_work(x, v, Mq, fm.fn, 1.0, 8.0, clamped=(tags, 1),
                                                 n_clamp=n_hat))

    def force():
        b = fem.Function(V)
        fem.assemble_vector(b.x.array, form)
        return b.x.array.reshape(-1, 3).copy()

    f0 = force()
    Q = rotation_matrix([0.3, -1.0, 0.7], 1.1)
    shift = np.array([0.2, -3.0, 5.0])
    xa = x.x.array.reshape(-1, 3)
    xa[:] = xa @ Q.T + shift
    n_hat.value[:] = Q @ np.array([0.0, 0.0, 1.0])
    k1 = _cell_curvature(x, msh)
    t1, t1sq = kinks()
    f1 = force()
    assert np.abs(k1 - k0).max() < 1e-9
    assert np.abs(t1 - t0).max() < 1e-12
    assert t1sq == pytest.approx(t0sq, rel=1e-8, abs=1e-16)
    assert np.abs(f1 - f0 @ Q.T).max() < 1e-9 * np.abs(f0).max()


def test_facet_moment_fill():
    """DG1 facet moment reproduces the quadrature values at the quadrature points; DG0 the mean."""
    p, c = plies.aligned_lattice((1.0, 1.0), (0.0, 0.0), 0.0, 0.25)
    ply = flat_ply(p, c)
    nc = compat.num_owned_cells(ply.msh)
    M = np.random.default_rng(2).standard_normal((nc * 3, 3))
    pts, _ = compat.quadrature_rule(2)
    for deg in (0, 1):
        fm = bending.FacetMoment(ply.msh, degree=deg)
        fm.set(M)
        vals = compat.eval_expression(fm.fn, pts, ply.msh, np.arange(nc, dtype=np.int32))
        vals = vals.reshape(nc, 3, 3)
        want = M.reshape(nc, 3, 3)
        if deg == 0:
            want = np.repeat(want.mean(axis=1, keepdims=True), 3, axis=1)
        assert np.abs(vals - want).max() < 1e-12
