"""The numba bending force (bending_kernel.NumbaBending) equals the dolfinx assembly of the UFL
bending forms (shell.UFLBending, the definition) to round-off.

Small P2 plies (aligned lattice at 30°, unstructured gmsh), large smooth deformations (a rigid
rotation by a large angle, bending to a curvature radius of the order of the ply size, some
in-plane stretch and shear), random M_ref at every point: interior edges only, with two clamps
whose prescribed normals n̂ are turned, with the symmetrising term on and off. The forces
agree to ≤ 1e-11 relative to their largest entry (measured ≈ 1e-13). The same comparison runs
in a subprocess on 2 MPI ranks (ghost cells, facets on the process boundary counted once),
and 1 vs 2 ranks give the same force at the same nodes.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fenicsx_drape.physics.bending import NumbaBending, UFLBending
from fenicsx_drape.physics.material import FabricLaw
from fenicsx_drape.model.build import boundary_facets_in
from fenicsx_drape.model.plies import aligned_lattice, unstructured_mesh
from fenicsx_drape.model.discretisation import build_ply
from fenicsx_drape.physics.loads import rotation_matrix
from mpi_launch import mpi_launcher

LAW = FabricLaw(C11=1e4, C22=8e3, c12_coeffs=np.array([0.088, -0.83, 2.92, -4.01, 2.03]),
                D11=10.5, D22=4.3, D12=1.3)
TOL = 1e-11
SIZE = (40.0, 20.0)
ALL = {"ymin": -1e9, "ymax": 1e9}


def make_ply(kind, comm=MPI.COMM_WORLD, warp=30.0):
    if comm.rank == 0:
        pts, cells = (aligned_lattice(SIZE, (0.0, 0.0), warp, 4.0) if kind == "aligned"
                      else unstructured_mesh(SIZE, (0.0, 0.0), 4.0))
    else:
        pts, cells = np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64)
    return build_ply("p", comm, pts, cells, 2, LAW, 6.3e-10, warp)


def deformed(X, seed):
    """A smooth large deformation of the reference positions X (n, 3): in-plane stretch and
    shear, bending onto a cylinder of radius R about a tilted axis plus a saddle, then a large
    rigid rotation and translation. Deterministic in ``seed`` (any rank gives the same map)."""
    rng = np.random.default_rng(seed)
    x = X.copy()
    # in-plane stretch (few %) and shear
    G = np.eye(2) + 0.05 * rng.uniform(-1, 1, (2, 2))
    x[:, :2] = X[:, :2] @ G.T
    # bend onto a cylinder of radius R about the direction d (in the plane)
    R = rng.uniform(15.0, 30.0)
    phi = rng.uniform(0, np.pi)
    d = np.array([np.cos(phi), np.sin(phi)])
    e = np.array([-d[1], d[0]])
    s = x[:, :2] @ e
    a = x[:, :2] @ d
    y = np.empty_like(x)
    y[:, :2] = a[:, None] * d + (R * np.sin(s / R))[:, None] * e
    y[:, 2] = R * (1.0 - np.cos(s / R))
    # a saddle on top, and a gentle twist
    u = X[:, 0] - 20.0
    v = X[:, 1] - 10.0
    y[:, 2] += 0.004 * (u ** 2 - v ** 2) + 0.002 * u * v
    Q = rotation_matrix(rng.standard_normal(3), rng.uniform(1.0, 3.0))
    return y @ Q.T + rng.standard_normal(3)


def random_moments(ply, seed, comm):
    """Random M_ref (n_points, 3): the same value at a reference point on any rank (it is a
    function of the reference coordinates of the point, so 1 and 2 ranks can be compared)."""
    nc, nq = ply.wdet.shape
    X = ply.X.reshape(-1, 3)
    # reference coordinates of the quadrature points: Σ φ_i(ξ_q) X_i (straight P2 cells)
    from fenicsx_drape import compat
    phi = compat.lagrange_tabulate(2, ply.quad_points, 0)[0]              # (n_q, 6)
    Xq = np.einsum("qi,cik->cqk", phi, X[ply.cell_dofs][..., :2]).reshape(-1, 2)
    rng = np.random.default_rng(seed)
    k = rng.uniform(0.05, 0.4, (3, 2, 4))
    ph = rng.uniform(0, 2 * np.pi, (3, 2, 4))
    M = np.zeros((nc * nq, 3))
    for j in range(3):
        for m in range(4):
            M[:, j] += np.sin(k[j, 0, m] * Xq[:, 0] + ph[j, 0, m]) * np.cos(k[j, 1, m] * Xq[:, 1]
                                                                            + ph[j, 1, m])
    return 3.0 * M


def both_forces(ply, seed, clamps, symmetric, comm, normals=None):
    """(numba force, UFL force, numba object) on the owned entries at the deformed state."""
    X = ply.X.reshape(-1, 3)
    ply.x[:] = deformed(X, seed).ravel()
    facets = [boundary_facets_in(ply, b) for b in clamps]
    nb = NumbaBending(ply, facets, (), symmetric=symmetric)
    ub = UFLBending(ply, facets, (), symmetric=symmetric)
    rng = np.random.default_rng(seed + 100)
    for k in range(len(clamps)):
        n = rng.standard_normal(3) if normals is None else np.asarray(normals[k], float)
        n /= np.linalg.norm(n)
        nb.n_hat[k].value[:] = n
        ub.n_hat[k].value[:] = n
    M = random_moments(ply, seed + 200, comm)
    nb.set_moments(M)
    ub.set_moments(M)
    n3 = 3 * ply.n_owned
    return nb.force()[:n3].copy(), ub.force()[:n3].copy(), nb, ub


def rel_error(a, b, comm):
    err = comm.allreduce(float(np.abs(a - b).max()) if a.size else 0.0, op=MPI.MAX)
    scale = comm.allreduce(float(np.abs(b).max()) if b.size else 0.0, op=MPI.MAX)
    return err / scale, scale


CLAMPS = [{"xmin": -1.0, "xmax": 0.1, **ALL}, {"xmin": 39.9, "xmax": 41.0, **ALL}]


@pytest.mark.parametrize("kind", ["aligned", "unstructured"])
@pytest.mark.parametrize("symmetric", [True, False], ids=["symmetric", "incomplete"])
@pytest.mark.parametrize("clamped", [False, True], ids=["interior", "clamped"])
def test_numba_force_equals_ufl(kind, symmetric, clamped):
    comm = MPI.COMM_WORLD
    ply = make_ply(kind, comm)
    for seed in (1, 2):
        fn, fu, nb, ub = both_forces(ply, seed, CLAMPS if clamped else [], symmetric, comm)
        err, scale = rel_error(fn, fu, comm)
        assert scale > 1.0                                # a real force
        assert err <= TOL, err
        n_cl = comm.allreduce(int(nb.clamp_of_facet.size), op=MPI.SUM)
        assert (n_cl > 0) == clamped
        assert (nb.f_clamp is not None) == clamped and (ub.f_clamp is not None) == clamped
        if clamped:                       # the clamped-edge terms alone, on both paths
            n3 = 3 * ply.n_owned
            err_c, scale_c = rel_error(nb.f_clamp.x.array[:n3], ub.f_clamp.x.array[:n3], comm)
            assert scale_c > 0.0 and err_c <= TOL, err_c


def test_clamp_terms_alone_equal_ufl():
    """M_ref = 0 and a flat ply bent only near the clamps: the clamped-edge kink (against a
    rotated n̂) and its penalty dominate; the two paths still agree."""
    comm = MPI.COMM_WORLD
    ply = make_ply("unstructured", comm)
    X = ply.X.reshape(-1, 3)
    facets = [boundary_facets_in(ply, b) for b in CLAMPS]
    ply.x[:] = (X @ rotation_matrix([0.2, 1.0, -0.4], 0.7).T).ravel()
    for sym in (True, False):
        nb = NumbaBending(ply, facets, (), symmetric=sym)
        ub = UFLBending(ply, facets, (), symmetric=sym)
        for k, n in enumerate(([0.0, -np.sin(0.8), np.cos(0.8)], [np.sin(0.5), 0.0, np.cos(0.5)])):
            nb.n_hat[k].value[:] = n
            ub.n_hat[k].value[:] = n
        M = np.zeros((ply.n_points, 3))
        nb.set_moments(M)
        ub.set_moments(M)
        n3 = 3 * ply.n_owned
        err, scale = rel_error(nb.force()[:n3], ub.force()[:n3], comm)
        assert scale > 1.0 and err <= TOL, err
        # the clamped-edge terms alone (the slope clamps' force, whose work the solver counts
        # as the clamps'): here they are the whole force, so f_clamp equals f_b on both paths
        err_c, scale_c = rel_error(nb.f_clamp.x.array[:n3], ub.f_clamp.x.array[:n3], comm)
        assert scale_c > 1.0 and err_c <= TOL, err_c
        assert rel_error(ub.f_clamp.x.array[:n3], ub.f_b.x.array[:n3], comm)[0] <= TOL


def test_rigid_motion_gives_no_penalty_force():
    """A rigidly moved flat ply with M_ref = 0 and no clamps: θ = 0 on every edge, f = 0."""
    comm = MPI.COMM_WORLD
    ply = make_ply("aligned", comm)
    X = ply.X.reshape(-1, 3)
    ply.x[:] = (X @ rotation_matrix([1.0, 2.0, 3.0], 2.5).T + [1.0, -2.0, 3.0]).ravel()
    nb = NumbaBending(ply)
    nb.set_moments(np.zeros((ply.n_points, 3)))
    f = nb.force()
    # round-off of θ (~1e-15 rad) times the penalty α D̄/h·|F| ≈ 80 N·mm: ~1e-12 N; the forces
    # of the deformations above are O(10) N
    assert comm.allreduce(float(np.abs(f).max()) if f.size else 0.0, op=MPI.MAX) < 1e-10


def test_solver_uses_numba_by_default():
    from fenicsx_drape.scene import load_scene
    root = Path(__file__).resolve().parent.parent
    scene = load_scene(root / "demos" / "cantilever_warp.toml", ["output.frames=0"])
    assert scene.solver.bending_assembly == "numba"
    scene = load_scene(root / "demos" / "cantilever_warp.toml",
                       ["output.frames=0", "solver.bending_assembly=ufl"])
    assert scene.solver.bending_assembly == "ufl"


# --- 2 MPI ranks -------------------------------------------------------------------------------

def _mpi_main(out):
    """Run on 1 or 2 ranks: numba vs UFL on this partition, and the numba force gathered by
    reference node coordinates (for the 1 vs 2 ranks comparison)."""
    comm = MPI.COMM_WORLD
    rows = []
    worst = 0.0
    for kind in ("aligned", "unstructured"):
        ply = make_ply(kind, comm)
        for symmetric in (True, False):
            fn, fu, _, _ = both_forces(ply, 3, CLAMPS, symmetric, comm)
            err, _ = rel_error(fn, fu, comm)
            worst = max(worst, err)
            X = ply.X.reshape(-1, 3)[:ply.n_owned, :2]
            data = comm.gather(np.hstack([X, fn.reshape(-1, 3)]), root=0)
            if comm.rank == 0:
                a = np.vstack(data)
                a = a[np.lexsort((np.round(a[:, 1], 9), np.round(a[:, 0], 9)))]
                rows.append(a)
    if comm.rank == 0:
        np.savez(out, worst=worst, *rows)


@pytest.mark.mpi
def test_two_ranks_equal_ufl_and_one_rank(tmp_path):
    exe, env = mpi_launcher()
    here = Path(__file__).resolve().parent
    env["PYTHONPATH"] = os.pathsep.join([str(here.parent), str(here), env.get("PYTHONPATH", "")])
    code = "import test_bending_numba as t; import sys; t._mpi_main(sys.argv[1])"
    res = {}
    for n in (1, 2):
        out = tmp_path / f"np{n}.npz"
        p = subprocess.run([exe, "-n", str(n), sys.executable, "-c", code, str(out)], env=env,
                           capture_output=True, text=True, timeout=600, cwd=str(here))
        assert p.returncode == 0, p.stdout + p.stderr
        res[n] = np.load(out)
    for n in (1, 2):
        assert float(res[n]["worst"]) <= TOL, (n, float(res[n]["worst"]))
    keys = [k for k in res[1].files if k.startswith("arr_")]
    assert len(keys) == 4
    for k in keys:
        a, b = res[1][k], res[2][k]
        assert a.shape == b.shape
        assert np.abs(a[:, :2] - b[:, :2]).max() < 1e-9          # same nodes, same order
        scale = np.abs(a[:, 2:]).max()
        assert np.abs(a[:, 2:] - b[:, 2:]).max() <= TOL * scale


def test_solver_runs_agree():
    """The warp cantilever (demos/cantilever_warp.toml, P2, clamped slope) stepped 300 times
    with solver.bending_assembly = "numba" (cell term fused into the material kernel's pass)
    and "ufl": the same positions to round-off; the fused bending force equals the two-pass one."""
    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene
    root = Path(__file__).resolve().parent.parent
    x = {}
    for mode in ("numba", "ufl"):
        scene = load_scene(root / "demos" / "cantilever_warp.toml",
                           ["output.frames=0", "solver.progress_interval=0.0",
                            f"solver.bending_assembly={mode}"])
        solver = prepare(scene, log=lambda *a, **k: None)
        assert type(solver.plies[0].term("bending").bend).__name__ == {"numba": "NumbaBending",
                                                       "ufl": "UFLBending"}[mode]
        st = solver.plies[0]
        # numba: the cell term comes from the material kernel's pass (kernels.shell_forces)
        assert st.term("bending").fused_cells == (mode == "numba")
        for _ in range(300):
            solver.advance()
        x[mode] = (st.ply.x[:st.n3] - st.ply.X[:st.n3]).copy()
        if mode == "numba":
            # the fused force equals NumbaBending's own two-pass one (cell loop, then facets)
            fused = st.term("bending").f.copy()
            separate = st.term("bending").bend.force(cells=True).copy()
            assert np.abs(fused - separate).max() <= 1e-12 * np.abs(separate).max()
    comm = MPI.COMM_WORLD
    scale = comm.allreduce(float(np.abs(x["ufl"]).max()), op=MPI.MAX)
    err = comm.allreduce(float(np.abs(x["numba"] - x["ufl"]).max()), op=MPI.MAX)
    assert scale > 1e-3                                   # it has moved
    print(f"solver runs: max |Δx| numba − ufl = {err:.3g} (relative {err / scale:.3g})")
    assert err <= 1e-9 * scale, err / scale


def test_kink_half_angle_without_libm():
    """θ = 2 atan(s/(1 + c)) of the facet loops (half-angle steps and a Taylor series, so that
    the loop vectorises) against libm's atan: within 2e-15 relative over (−π, π), tiny angles
    included; odd in s; its derivatives θ_s = 2(1 + c)/((1 + c)² + s²), θ_c = −2s/(…) match
    central differences of libm's formula."""
    from fenicsx_drape.physics.geometry import half_angle as _half_angle
    th = np.concatenate([np.linspace(-np.pi + 1e-6, np.pi - 1e-6, 20001),
                         np.geomspace(1e-300, 1e-2, 60), -np.geomspace(1e-12, 3.0, 60)])
    for scale in (1.0, 0.93):                       # also off the unit circle (s² + c² ≠ 1)
        s, c = scale * np.sin(th), scale * np.cos(th)
        got = np.array([_half_angle(a, b) for a, b in zip(s, c)])
        expect = 2.0 * np.arctan(s / (1.0 + c))
        rel = np.abs(got[:, 0] - expect) / np.maximum(np.abs(expect), 1e-300)
        assert rel.max() <= 2e-15, rel.max()
        assert np.array_equal(np.array([_half_angle(-a, b)[0] for a, b in zip(s, c)]),
                              -got[:, 0])
    assert _half_angle(0.0, 1.0)[0] == 0.0
    h = 1e-6
    for s, c in ((0.3, 0.9), (-0.8, -0.4), (1e-3, 1.0)):
        ref = lambda s, c: 2.0 * np.arctan(s / (1.0 + c))
        _, th_s, th_c = _half_angle(s, c)
        assert th_s == pytest.approx((ref(s + h, c) - ref(s - h, c)) / (2 * h), rel=1e-8)
        assert th_c == pytest.approx((ref(s, c + h) - ref(s, c - h)) / (2 * h), rel=1e-8)
