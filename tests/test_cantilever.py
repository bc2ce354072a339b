"""Cantilever strips of G1151 under their own weight against the heavy elastica (docs/verification.md).

demos/cantilever_warp.toml (D11 = 10.5 N·mm) and demos/cantilever_weft.toml (D22 = 4.3 N·mm):
L = 150 mm, clamped in position and slope at X = 0, damped to static equilibrium (dynamic
relaxation; the scenes state the damping and the tension-stiffness scaling used). The reference
EI θ'' = −q(L−s)cos θ is solved with scipy in tests/references.py (κ = ρ_A g L³/D).

Fast (CI): warp and weft tip within 0.5 % and the whole midline at the default mesh (10 mm P2);
C11, C22 ×10 moves the tip by < 0.2 %; halving D moves it as the elastica says. Slow: the mesh
convergence table (`pytest -m slow`).
"""

import numpy as np
import pytest

from references import heavy_elastica
from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import ProbeSpec, load_scene

G = 9810.0
QUIET = ["output.frames=0", "solver.progress_interval=0"]
_cache = {}


def cantilever(path, tmp_dir, *overrides):
    """Run a cantilever scene with probes along the midline; returns (results, scene)."""
    key = (path, overrides)
    if key in _cache:
        return _cache[key]
    scene = load_scene(path, QUIET + list(overrides))
    ply = scene.plies[0]
    L, W = ply.size
    scene.probes = [ProbeSpec(f"s{j}", ply.name, (L * j / 10.0, W / 2.0)) for j in range(1, 11)]
    r = run_scene(scene, output=tmp_dir / f"run{len(_cache)}", log=lambda *a, **k: None)
    _cache[key] = (r, scene)
    return r, scene


def reference(scene):
    ply = scene.plies[0]
    m = scene.materials[ply.material]
    D = m.D11 if abs(ply.warp_angle) < 1e-9 else m.D22     # strip along x: warp at 0°, weft at 90°
    L = ply.size[0]
    return heavy_elastica(L, m.areal_density * G / D, n=1001), L


def tip_deflection(r, scene):
    L = scene.plies[0].size[0]
    return -r["probes"]["s10"]["displacement"][2] / L


@pytest.fixture(scope="module")
def tmp_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cantilever")


@pytest.mark.parametrize("direction", ["warp", "weft"])
def test_tip_and_midline_against_elastica(tmp_dir, direction):
    r, scene = cantilever(f"demos/cantilever_{direction}.toml", tmp_dir)
    ref, L = reference(scene)
    d = tip_deflection(r, scene)
    err = (d - ref["delta_over_L"]) / ref["delta_over_L"]
    assert abs(err) < 5e-3, f"{direction}: tip δ/L {d:.5f} vs elastica {ref['delta_over_L']:.5f} ({err:+.2e})"
    # the whole midline: each probe at arc length s = X against the elastica (x(s), z(s))
    for j in range(1, 11):
        s = L * j / 10.0
        pos = np.array(r["probes"][f"s{j}"]["position"])
        want = np.array([np.interp(s, ref["s"], ref["x"]), np.interp(s, ref["s"], ref["z"])])
        dev = np.hypot(pos[0] - want[0], pos[2] - want[1]) / L
        assert dev < 2e-3, f"{direction}: midline at s = {s} off by {dev:.2e} L"
        assert abs(pos[1] - scene.plies[0].size[1] / 2) < 2e-3 * L   # lateral drift (one-way lattice diagonals, weak C12): 1.5e-4 L warp, 1e-3 L weft
    # static: the kinetic energy is gone, the energy balance closes, work went into bending
    e = r["energies"]
    assert e["kinetic"] < 1e-6 * e["internal"]
    assert abs(e["balance_error"]) < 1e-9
    assert e["bending"] > 0.99 * e["internal"]
    assert r["time_step_info"]["limited_by"].startswith("bending")


def test_independent_of_tension_stiffness(tmp_dir):
    """C11, C22 ×10 (membrane-limited step then): the tip moves by < 0.2 %."""
    r0, s0 = cantilever("demos/cantilever_warp.toml", tmp_dir)
    r1, s1 = cantilever("demos/cantilever_warp.toml", tmp_dir, "material.G1151.C11=100000.0",
                        "material.G1151.C22=100000.0")
    d0, d1 = tip_deflection(r0, s0), tip_deflection(r1, s1)
    assert abs(d1 / d0 - 1.0) < 2e-3, (d0, d1)
    assert r1["time_step_info"]["limited_by"].startswith("membrane")


def test_halving_D_follows_elastica(tmp_dir):
    """D11 / 2 doubles κ: the tip ratio follows the elastica's (1.99 → 3.98) within 0.2 %."""
    r0, s0 = cantilever("demos/cantilever_warp.toml", tmp_dir)
    r1, s1 = cantilever("demos/cantilever_warp.toml", tmp_dir, "material.G1151.D11=5.25",
                        "solver.end_time=0.85", "solver.damping=28.0")
    ref0, _ = reference(s0)
    ref1, _ = reference(s1)
    sim = tip_deflection(r1, s1) / tip_deflection(r0, s0)
    want = ref1["delta_over_L"] / ref0["delta_over_L"]
    assert want > 1.5                                     # a strongly nonlinear change
    assert abs(sim / want - 1.0) < 2e-3, (sim, want)


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["warp", "weft"])
@pytest.mark.parametrize("kind,h", [("aligned", 5.0), ("unstructured", 10.0), ("unstructured", 5.0)])
def test_mesh_convergence(tmp_dir, direction, kind, h):
    r, scene = cantilever(f"demos/cantilever_{direction}.toml", tmp_dir,
                          f"ply.0.mesh.size={h}", f'ply.0.mesh.kind="{kind}"')
    ref, L = reference(scene)
    err = (tip_deflection(r, scene) - ref["delta_over_L"]) / ref["delta_over_L"]
    print(f"{direction} {kind} h = {h}: tip error {err:+.3e}, {r['steps']} steps, "
          f"{r['solver_wall_time_s']:.1f} s")
    assert abs(err) < 5e-3


def test_bending_scene_keys():
    """Bending scene keys: P2 is the default for a bending ply, P1 off the aligned lattice is refused; an edge moment
    needs a bending ply; clamp.slope is 'clamped' or 'free'."""
    from fenicsx_drape.scene import SceneError
    s = load_scene("demos/cantilever_warp.toml", ["ply.0.mesh={kind = \"aligned\", size = 10.0}"])
    assert s.plies[0].mesh.degree == 2 and s.clamps[0].slope == "clamped"
    with pytest.raises(SceneError, match="needs mesh.kind"):
        load_scene("demos/cantilever_warp.toml", ["ply.0.mesh={kind = \"unstructured\", size = 10.0, degree = 1}"])
    with pytest.raises(SceneError, match="slope"):
        load_scene("demos/cantilever_warp.toml", ["clamp.0.slope=\"hinged\""])
    with pytest.raises(SceneError, match="no bending stiffness"):
        load_scene("demos/rollup.toml", ["material.G1151.D11=0.0", "material.G1151.D22=0.0"])
    s = load_scene("demos/bias_extension.toml")
    assert s.plies[0].mesh.degree == 1 and s.solver.tension_stiffness_scaling == 1.0


def exact_critical_step(solver):
    """2/ω_max of the ply's assembled internal force linearised about its flat reference (the
    law's state reset before every evaluation, so f is the tangent's force), on the dofs no
    clamp holds, with the lumped mass M: ω_max² = λ_max(M^{-½} K M^{-½}) by Lanczos (eigsh)
    on K v from central differences of the solver's own force, the reference against which
    the step estimate (element eigenvalues, bending.bending_time_step) is a bound."""
    import scipy.sparse.linalg as spla

    st = solver.plies[0]
    names = [n for n in ("F_prev", "S", "state", "gamma", "kappa", "M") if hasattr(st, n)]
    frozen = {n: getattr(st, n).copy() for n in names}
    x0 = st.ply.x.copy()
    free = ~st.clamped
    s = 1.0 / np.sqrt(st.ply.mass[free])
    eps = 1e-7

    def force(x):
        for n in names:
            getattr(st, n)[:] = frozen[n]
        st.ply.x[:] = x
        st.internal_force()
        return st.f_int.copy()

    def matvec(v):
        u = np.zeros_like(x0)
        u[free] = s * np.ravel(v)
        return s * ((force(x0 + eps * u) - force(x0 - eps * u)) / (2 * eps))[free]

    n = int(free.sum())
    A = spla.LinearOperator((n, n), matvec=matvec, dtype=float)
    lam = spla.eigsh(A, k=1, which="LA", tol=1e-8, return_eigenvectors=False)[0]
    force(x0)
    return 2.0 / np.sqrt(lam)


@pytest.mark.parametrize("alpha", [4.0, 16.0, 32.0])
def test_bending_penalty_sweep(tmp_dir, alpha):
    """Bending penalty sweep: the interior-penalty factor α of the edge terms (scene
    default 8) changes the bending stiffness of the edges only, so the warp cantilever's tip must
    stay on the heavy elastica (within 0.5 % as at α = 8) for α = 4 … 32; and the automatic
    step must stay a bound of the stable step as the stiffer penalty raises the highest
    frequency: at or below 2/ω_max of the assembled operator (:func:`exact_critical_step`),
    and not wastefully low (≥ 0.5 of it). Measured, exact / estimate: α = 4 29.2 / 26.8 µs
    (the membrane's mode on top), α = 32 14.5 / 11.4 µs."""
    from mpi4py import MPI
    from fenicsx_drape.run import prepare

    r8, scene = cantilever("demos/cantilever_warp.toml", tmp_dir)
    r, _ = cantilever("demos/cantilever_warp.toml", tmp_dir, f"solver.bending_penalty={alpha}")
    ref, L = reference(scene)
    d = tip_deflection(r, scene)
    err = (d - ref["delta_over_L"]) / ref["delta_over_L"]
    print(f"α = {alpha:g}: tip error {err:+.2e}, steps {r['steps']} (α = 8: {r8['steps']})")
    assert abs(err) < 5e-3
    assert abs(r["energies"]["balance_error"]) < 1e-9
    solver = prepare(load_scene("demos/cantilever_warp.toml",
                                QUIET + [f"solver.bending_penalty={alpha}"]),
                     MPI.COMM_SELF, log=lambda *a, **k: None)
    exact = exact_critical_step(solver)
    estimate = solver.dt_info["critical"]
    print(f"α = {alpha:g}: critical step {exact:.4g} s, estimate {estimate:.4g} s "
          f"({solver.dt_info['limited_by']})")
    assert estimate <= exact * (1 + 1e-6)
    assert estimate >= 0.5 * exact
    assert r["time_step"] <= exact
