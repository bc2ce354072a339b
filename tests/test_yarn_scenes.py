"""P1 plies with rotation-free yarn bending through the real solver (docs/method.md §4c).

The G1151 cantilevers of demos/cantilever_warp.toml and demos/cantilever_weft.toml on degree 1
(the yarn-hinge term of physics/yarn_bending.py), at the real C11 = C22 = 1e4 N/mm with no
tension scaling, against the heavy elastica (tests/references.py). The strip is 40 mm wide
with "centre" diagonals and an even number of cells across, so its lumped mass is symmetric
about its centre line (a strip one cell wide with "one_way" diagonals carries s²/3 and s²/6 at
opposite tip corners, a load that twists it); the tip probe sits on that line. Also: the scene
keys, the stable step of the hinges in the time-step report, the same answer on 1 and 2
ranks, a bitwise restart, and the end-moment roll-up (half a turn: with D12 = 0 a strongly
rolled strip goes lateral, tests/test_rollup.py).
"""

import math

import numpy as np
import pytest

from references import heavy_elastica, rollup_tip
from fenicsx_drape.physics.yarn_bending import positions, support_hinges, turning_angle
from fenicsx_drape.run import prepare, run_scene
from fenicsx_drape.scene import ProbeSpec, SceneError, load_scene

G = 9810.0
L, W = 150.0, 40.0
#: damping ≈ 2 ω₁ (critical for the first mode, ω₁ = 3.516 √(D/(ρ_A L⁴))) and an end time of
#: about 10/ω₁ (the remaining transient below 1e-4 of the deflection)
RELAX = {"warp": (40.0, 0.5), "weft": (26.0, 0.7)}


def p1_overrides(h, extra=()):
    return ["output.frames=0", "solver.progress_interval=0",
            f'ply.0.mesh={{kind = "aligned", size = {h}, degree = 1, diagonals = "centre"}}',
            f"ply.0.size=[{L}, {W}]", "solver.tension_stiffness_scaling=1.0", *extra]


def cantilever(direction, h, tmp_path, extra=()):
    damping, end = RELAX[direction]
    scene = load_scene(f"demos/cantilever_{direction}.toml",
                       p1_overrides(h, [f"solver.damping={damping}", f"solver.end_time={end}",
                                        *extra]))
    scene.probes = [ProbeSpec("tip", "strip", (L, W / 2))]
    r = run_scene(scene, output=tmp_path / f"{direction}_{h:g}", log=lambda *a, **k: None)
    m = scene.materials["G1151"]
    D = m.D11 if direction == "warp" else m.D22
    ref = heavy_elastica(L, m.areal_density * G / D, n=1001)["delta_over_L"]
    delta = -r["probes"]["tip"]["displacement"][2] / L
    return r, delta / ref - 1.0, m, D


def test_scene_keys():
    """Degree 1 with D11, D22 > 0 on the aligned lattice is accepted (P2 stays the default);
    off the lattice, or with D12 (twist), it is refused with the reason."""
    s = load_scene("demos/cantilever_warp.toml", ["ply.0.mesh.degree=1"])
    assert s.plies[0].mesh.degree == 1
    assert load_scene("demos/cantilever_warp.toml").plies[0].mesh.degree == 2
    with pytest.raises(SceneError, match="aligned"):
        load_scene("demos/cantilever_warp.toml",
                   ['ply.0.mesh={kind = "unstructured", size = 10.0, degree = 1}'])
    with pytest.raises(SceneError, match="D12"):
        load_scene("demos/cantilever_warp.toml",
                   ["ply.0.mesh.degree=1", "material.G1151.D12=1.0"])


@pytest.mark.parametrize("direction", ["warp", "weft"])
def test_coarse_cantilever(tmp_path, direction):
    """20 mm lattice (8 hinges along L): the tip within 2 % of the heavy elastica (the O(h²)
    error of the hinges there is 1.3–1.5 %, see the slow test), the membrane energy below
    1e-4 of the bending energy (no locking), the ply at rest; the hinges' stable step in the
    time-step report, between 2/√(1.25·2 λ₀) and 2/√λ₀, λ₀ = 16 (D/ℓ_x⁴ + D_across/ℓ_y⁴)/ρ_A
    the interior bound of a uniform lattice (docs/method.md §4c; 25 % more next to a clamp, at
    most twice at a corner)."""
    r, err, m, D = cantilever(direction, 20.0, tmp_path)
    e = r["energies"]
    assert abs(err) < 0.02, err
    assert 0.0 < e["membrane"] < 1e-4 * e["bending"]
    assert e["kinetic"] < 1e-6 * e["bending"]
    info = r["time_step_info"]
    lx, ly = L / round(L / 20.0), W / round(W / 20.0)    # the lattice steps along and across
    D_across = m.D22 if direction == "warp" else m.D11
    lam0 = 16.0 * (D / lx ** 4 + D_across / ly ** 4) / m.areal_density
    assert 2.0 / math.sqrt(2.5 * lam0) <= info["bending_critical"] <= 2.0 / math.sqrt(lam0)
    assert "membrane" in info["limited_by"]          # the real C11: the tension wave limits


def hinge_energies(term):
    """Σ ½ A D κ² of the interior hinges and of the clamp hinges (those with a virtual node),
    from the term's current positions by the definition (κ = φ/ℓ, M = D κ from rest)."""
    hd = term.hinges
    x = term.ply.x.reshape(-1, 3)[:term.n_nodes]
    xv = term.xv.reshape(-1, 3)
    phi = turning_angle(*(positions(x, xv, hd.nodes[:, k]) for k in range(5)), hd.sign)
    kappa = phi * hd.inv_ell
    e = 0.5 * hd.width / hd.inv_ell * hd.D * kappa ** 2
    clamp = support_hinges(hd.nodes, term.n_nodes, len(xv))
    return float(e[~clamp].sum()), float(e[clamp].sum())


@pytest.mark.parametrize("angle", [0.0, 30.0])
def test_slope_clamp_work(angle):
    """The P1 warp cantilever (20 mm, real C) whose clamp turns its edge by ``angle`` about y
    (smooth ramp, then damped towards rest): the energy balance W_ext − W_int − K − W_damp = 0
    to 1e-9; the clamp hinges' force is the slope clamps' (energies "slope_clamps", moved
    from the internal to the external work, as on P2), so the internal "bending" work is the
    interior hinges' Σ ½ A D κ², evaluated from the final positions, fixed clamp or turning;
    a fixed clamp's work is minus the energy its hinges store (it does none through its
    virtual nodes), a turning one's is not."""
    rot = [f"clamp.0.rotation={{axis = [0.0, 1.0, 0.0], angle = {angle}}}",
           "clamp.0.ramp_time=0.05"] if angle else []
    scene = load_scene("demos/cantilever_warp.toml",
                       p1_overrides(20.0, ["solver.damping=40.0", "solver.end_time=0.15",
                                           *rot]))
    solver = prepare(scene, log=lambda *a, **k: None)
    e = solver.run().energies
    bending = solver.plies[0].term("bending")
    e_interior, e_clamp = hinge_energies(bending)
    print(f"angle {angle:g}°: bending work {e['bending']:.6g}, interior hinges "
          f"{e_interior:.6g}, slope clamps {e['slope_clamps']:.6g}, clamp hinges {e_clamp:.6g}, "
          f"balance {e['balance_error']:.2e}")
    assert abs(e["balance_error"]) < 1e-9
    assert e["bending"] == pytest.approx(e_interior, rel=2e-3)   # not at rest: O(Δt v)
    if angle:
        assert abs(e["slope_clamps"] + e_clamp) > 0.1 * e_clamp
    else:
        assert e["slope_clamps"] == pytest.approx(-e_clamp, rel=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["warp", "weft"])
def test_cantilever_converges_to_the_heavy_elastica(tmp_path, direction):
    """20/10/5 mm lattices: within 0.5 % at 5 mm, O(h²) (each halving at least 1.7 in log₂),
    the membrane energy below 0.1 % of the bending energy."""
    errs = []
    for h in (20.0, 10.0, 5.0):
        r, err, _, _ = cantilever(direction, h, tmp_path)
        e = r["energies"]
        print(f"{direction} h = {h:g} mm: error {100 * err:.3f} %, membrane/bending "
              f"{e['membrane'] / e['bending']:.2e}, {r['steps']} steps")
        assert e["membrane"] < 1e-3 * e["bending"]
        errs.append(abs(err))
    assert errs[-1] < 5e-3
    assert np.all(np.log2(np.array(errs[:-1]) / np.array(errs[1:])) > 1.7), errs


@pytest.mark.slow
def test_end_moment_rollup_half_turn(tmp_path):
    """demos/rollup.toml on P1 (5 mm, C = 1e4 N/mm unscaled, D12 = 0): the follower end moment
    m = π D11/L rolls the strip into half a circle of radius D11/m; the tip within 0.1 % of L
    of the closed form (tests/references.py rollup_tip)."""
    D, Lr = 10.5, 100.0
    m = math.pi * D / Lr
    scene = load_scene("demos/rollup.toml", [
        "output.frames=0", "solver.progress_interval=0", "solver.tension_stiffness_scaling=1.0",
        'ply.0.mesh={kind = "aligned", size = 5.0, degree = 1, diagonals = "centre"}',
        f"edge_moment.0.moment={m}"])
    r = run_scene(scene, output=tmp_path / "rollup", log=lambda *a, **k: None)
    tip = r["probes"]["tip"]["position"]
    x_ref, z_ref = rollup_tip(Lr, D, m)
    err = math.hypot(tip[0] - x_ref, tip[2] - z_ref) / Lr
    print(f"half-turn roll-up: tip {tip}, exact ({x_ref:.4f}, {z_ref:.4f}), error {err:.2e} L")
    assert err < 1e-3


def _cli_args(h, end_time, frames):
    return ["demos/cantilever_warp.toml",
            "--set", f'ply.0.mesh={{kind="aligned",size={h},degree=1,diagonals="centre"}}',
            "--set", f"ply.0.size=[{L},{W}]", "--set", "solver.tension_stiffness_scaling=1.0",
            "--set", f"solver.end_time={end_time}", "--set", f"output.frames={frames}",
            "--set", 'output.fields=["displacement"]', "--set", f"probe.0.point=[{L},{W / 2}]",
            "--set", "solver.progress_interval=0.0"]


@pytest.mark.mpi
def test_one_and_two_ranks_agree(tmp_path):
    """The P1 warp cantilever's transient (10 mm, 0.02 s) on 1 and 2 ranks: the hinges whose
    centre a rank owns, their other nodes brought with the solver's ghost update of the
    positions and their forces sent back with the forces' (term.py: halos_forward,
    halos_reverse): tip and energies to 1e-8."""
    from test_mpi import mpirun
    args = _cli_args(10.0, 0.02, 2)
    r1 = mpirun(1, args[0], tmp_path / "np1", args[1:])
    r2 = mpirun(2, args[0], tmp_path / "np2", args[1:])
    assert r1["ranks"] == 1 and r2["ranks"] == 2 and r1["steps"] == r2["steps"]
    p1, p2 = (np.array(r["probes"]["tip"]["position"]) for r in (r1, r2))
    assert abs(p1[2]) > 1.0
    assert np.abs(p1 - p2).max() <= 1e-8 * np.abs(p1).max()
    for key in ("bending", "membrane", "external", "kinetic"):
        assert r2["energies"][key] == pytest.approx(r1["energies"][key], rel=1e-8)


def test_stop_and_restart_is_bitwise(tmp_path):
    """A P1 bending run stopped at a step and restarted from its checkpoint (the hinges' M, κ,
    work and virtual-node positions are term state) gives the uninterrupted run bit for bit."""
    from fenicsx_drape.cli import main
    from test_checkpoint import assert_same_run
    args = _cli_args(20.0, 0.01, 2) + ["-q"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["run", *args, "--output", str(full)]) == 0
    assert main(["run", *args, "--output", str(part), "--stop-at", "1500"]) == 4
    assert main(["run", *args, "--output", str(part), "--restart",
                 str(part / "checkpoint.h5")]) == 0
    assert_same_run(full, part)
