"""Hemisphere forming: tools and contact in the step loop.

Fast cases (< 90 s together): a ply flat on the die under a force-controlled blank holder
(penetration < 5 % of the thickness, holder force carried by the die), the 4-fold symmetry of
a single 0/90 ply's shear map over the punch (short stroke, coarse), and 1 vs 2 MPI ranks on
a tiny contact scene. The full demos are `make demo` / tests marked slow.
"""

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

from fenicsx_drape.model.placement import ply_heights
from fenicsx_drape.run import prepare, run_scene
from fenicsx_drape.scene import SceneError, validate
from mpi_launch import mpi_launcher

MATERIAL = {"areal_density": 6.3e-10, "thickness": 1.3, "C11": 10000.0, "C22": 10000.0,
            "C12": [0.088, -0.83, 2.92, -4.01, 2.03], "D11": 0.0, "D22": 0.0}


def scene_dict(plies, tooling, end_time, contact=None, gravity=True, name="contact_test",
               tension_scaling=0.01):
    d = {"scene": {"name": name}, "material": {"G1151": dict(MATERIAL)}, "ply": plies,
         "tooling": tooling,
         "solver": {"end_time": end_time, "tension_stiffness_scaling": tension_scaling,
                    "progress_interval": 0.0, "history_points": 50},
         "output": {"frames": 0}}
    if gravity:
        d["gravity"] = {"acceleration": [0.0, 0.0, -9810.0]}
    if contact is not None:
        d["contact"] = contact
    return d


def flat_under_holder(n_plies=1, force=20.0):
    plies = [{"name": f"p{k}", "material": "G1151", "size": [40.0, 40.0],
              "origin": [100.0, -20.0], "warp_angle": 0.0,
              "mesh": {"kind": "aligned", "size": 5.0, "degree": 1}} for k in range(n_plies)]
    tooling = {"kind": "hemisphere", "punch_stroke": 0.0, "tool_friction": 0.2,
               "holder": {"mode": "force", "force": force, "ramp_time": 0.0005, "mass": 1e-6}}
    # mass 1e-6 t (the patch's own order): the default, a 19.5 kg steel ring, would swing on
    # the patch's contact springs with a period 2π√(M/k) ≈ 1.8 ms, longer than this 1 ms run
    # full tension stiffness: the penalty k = α m/Δt² and so the penetration p ≈ pΔt²/(α ρ_A)
    # depend on the step (with tension_stiffness_scaling = 0.01, Δt × 10: p × 100, 0.1 mm here)
    return scene_dict(plies, tooling, 0.001, tension_scaling=1.0)


@pytest.mark.parametrize("n_plies", [1, 2])
def test_flat_under_holder_penetration(tmp_path, n_plies):
    scene = validate(flat_under_holder(n_plies), "flat.toml")
    r = run_scene(scene, output=tmp_path, log=lambda *a, **k: None)
    c = r["contact"]
    # penetration below 5 % of the ply thickness, for tools and between the plies
    assert c["max_penetration"] < 0.05 * 1.3, c
    assert c["active_tool_nodes"] > 0
    if n_plies == 2:
        assert c["ply_pairs"] == [["p1", "p0"]] and c["active_ply_nodes"] > 0
    else:
        assert c["ply_pairs"] == []              # one ply: no ply–ply contact at all
    # the holder force (20 N) and the weight are carried by the die at the end
    fz_die = c["tools"]["die"]["final"]["force"][2]
    fz_holder = c["tools"]["holder"]["final"]["force"][2]
    weight = n_plies * 1600.0 * 6.3e-10 * 9810.0
    assert fz_holder == pytest.approx(20.0, rel=0.05)
    assert -fz_die == pytest.approx(20.0 + weight, rel=0.05)
    assert abs(r["energies"]["balance_error"]) < 0.02, r["energies"]


def test_scene_keys_validated():
    d = flat_under_holder()
    bad = copy.deepcopy(d)
    bad["tooling"]["holder"]["mode"] = "pressure"
    with pytest.raises(SceneError, match=r"tooling.holder\] mode"):
        validate(bad, "x.toml")
    bad = copy.deepcopy(d)
    bad["tooling"]["punch_raduis"] = 70.0
    with pytest.raises(SceneError, match="unknown key.*punch_raduis"):
        validate(bad, "x.toml")
    bad = copy.deepcopy(d)
    bad["contact"] = {"alpha_tool": 5.0}
    with pytest.raises(SceneError, match=r"\[contact\] alpha_tool"):
        validate(bad, "x.toml")
    bad = copy.deepcopy(d)
    bad["tooling"]["die_opening_radius"] = 60.0
    with pytest.raises(SceneError, match="die_opening_radius"):
        validate(bad, "x.toml")
    s = validate(copy.deepcopy(d), "x.toml")
    assert ply_heights(s) == pytest.approx([0.65])      # placed on the die
    assert s.contact.ply_friction == 0.2 and s.tooling.holder.mode == "force"


def one_ply_over_punch(size=200.0, h=10.0, stroke=12.0, end_time=0.012, diagonals="one_way"):
    mesh = {"kind": "aligned", "size": h, "degree": 1, "diagonals": diagonals}
    plies = [{"name": "ply0", "material": "G1151", "size": [size, size],
              "origin": [-0.5 * size, -0.5 * size], "warp_angle": 0.0, "mesh": mesh}]
    tooling = {"kind": "hemisphere", "punch_stroke": stroke, "tool_friction": 0.2,
               "holder": {"mode": "gap", "gap": 0.0}}
    d = scene_dict(plies, tooling, end_time, gravity=False, name="symmetry")
    d["solver"]["damping"] = 200.0
    return d


def test_single_ply_shear_map_fourfold_symmetry(tmp_path):
    """The discrete problem is exactly 4-fold symmetric (centred lattice, axisymmetric tools,
    0/90 yarns with C11 = C22): a cell and its images differ by round-off only, the order in
    which their sums run, grown through the step loop and the stick/slip and contact switches.
    Measured: 1e-10° against a largest shear of 4.7° (2e-11 of it); tolerance 1e-6 of the
    largest shear, room for a growth 5e4 times larger (another mesh numbering, another dolfinx)
    and far below a real asymmetry: the one-way diagonal lattice, mirror-symmetric about x = y
    only, is 2.5° off under the 90° rotation (its x = y mirror: 5e-12°)."""
    size, h = 200.0, 10.0
    # diagonals = "centre": the 0/90 lattice centred on the punch axis has the 4-fold symmetry
    # (one-way diagonals only have the mirror symmetry about x = y)
    scene = validate(one_ply_over_punch(size, h, diagonals="centre"), str(tmp_path / "sym.toml"))
    solver = prepare(scene, MPI.COMM_SELF, log=lambda *a, **k: None)
    res = solver.run(None)
    st = solver.plies[0]
    p = st.ply
    X = p.X.reshape(-1, 3)
    cen = X[p.cell_dofs].mean(axis=1)[:, :2]
    gam = np.degrees(st.gamma.reshape(p.cell_dofs.shape[0], -1).mean(axis=1))
    # |γ| per lattice square (two triangles: the split diagonal is not 4-fold symmetric)
    n = int(round(size / h))
    ij = np.floor((cen + 0.5 * size) / h).astype(int)
    sq = np.zeros((n, n))
    np.add.at(sq, (ij[:, 0], ij[:, 1]), 0.5 * gam)
    a = np.abs(sq)
    assert a.max() > 2.0, "the punch must shear the ply"
    for other in (np.rot90(a), a[::-1, :], a[:, ::-1], a.T):
        assert np.abs(a - other).max() < 1e-6 * a.max(), np.abs(a - other).max()
    assert res.contact["max_penetration"] < 0.05 * 1.3


def mpirun(n, scene, out):
    exe, env = mpi_launcher()
    cmd = [exe, "-n", str(n), sys.executable, "-m", "fenicsx_drape.cli", "run", str(scene),
           "--output", str(out), "--quiet"]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    with open(out / "results.json") as fh:
        return json.load(fh)


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(v)


def to_toml(d) -> str:
    """The scene dictionaries of these tests as TOML (tables, arrays of tables, inline rest)."""
    out = []
    for key, val in d.items():
        if isinstance(val, list) and val and isinstance(val[0], dict):
            for item in val:
                out.append(f"[[{key}]]")
                out += [f"{k} = {_value(x)}" for k, x in item.items()]
        elif isinstance(val, dict) and all(isinstance(x, dict) for x in val.values()) and val:
            for sub, table in val.items():
                out.append(f"[{key}.{sub}]")
                out += [f"{k} = {_value(x)}" for k, x in table.items()]
        else:
            out.append(f"[{key}]")
            out += [f"{k} = {_value(x)}" for k, x in val.items()]
    return "\n".join(out) + "\n"


@pytest.mark.mpi
def test_contact_one_and_two_ranks_agree(tmp_path):
    d = flat_under_holder(2)
    d["solver"]["end_time"] = 0.002
    d["probe"] = [{"name": "c", "ply": "p1", "point": [120.0, 0.0]}]
    scene = tmp_path / "tiny.toml"
    scene.write_text(to_toml(d))
    r1 = mpirun(1, scene, tmp_path / "np1")
    r2 = mpirun(2, scene, tmp_path / "np2")
    for name in ("die", "holder"):
        f1 = np.array(r1["contact"]["tools"][name]["final"]["force"])
        f2 = np.array(r2["contact"]["tools"][name]["final"]["force"])
        # normal force to 1e-6; the in-plane components are friction residue of order 1e-6 of
        # it (they change with the summation order across ranks): compared at that scale
        assert np.allclose(f1, f2, rtol=1e-6, atol=1e-5 * max(1.0, np.abs(f1).max()))
    p1, p2 = r1["probes"]["c"]["position"], r2["probes"]["c"]["position"]
    assert np.allclose(p1, p2, rtol=0, atol=1e-8)
    assert r1["contact"]["max_penetration"] == pytest.approx(r2["contact"]["max_penetration"],
                                                             rel=1e-6, abs=1e-12)


def test_meshed_tools_flat_under_holder(tmp_path):
    """representation = "mesh": the gmsh surfaces of meshes/hemisphere_tooling.py through the
    closest-point search carry the holder force like the exact primitives."""
    pytest.importorskip("gmsh")
    d = flat_under_holder(1)
    d["tooling"].update(representation="mesh", mesh_size=8.0)
    r = run_scene(validate(d, "mesh.toml"), output=tmp_path / "run",
                  log=lambda *a, **k: None)
    c = r["contact"]
    assert c["max_penetration"] < 0.05 * 1.3
    assert -c["tools"]["die"]["final"]["force"][2] == pytest.approx(20.0, rel=0.05)


@pytest.mark.parametrize("slope", [0.8, 1.25])
def test_ply_on_flat_tool_slips_at_the_coulomb_limit(tmp_path, slope):
    """A ply resting on the flat die top under gravity tilted by θ (tan θ = slope·μ, μ = tool
    friction 0.2): below the Coulomb limit (slope < 1) it sticks, above it slides as a rigid
    body with a = g (sin θ − μ cos θ) — the incline with Coulomb friction, so its displacement
    after the normal contact has settled is ½ a t² (closed form). The holder is lifted 10 mm off
    the ply (no contact), the normal penalty oscillation is damped by contact.damping_ratio."""
    mu, g = 0.2, 9810.0
    theta = np.arctan(slope * mu)
    d = flat_under_holder(1)
    d["tooling"]["holder"] = {"mode": "gap", "gap": 10.0}
    d["gravity"] = {"acceleration": [g * np.sin(theta), 0.0, -g * np.cos(theta)]}
    d["contact"] = {"damping_ratio": 0.5}
    t_end = 0.02
    d["solver"]["end_time"] = t_end
    d["probe"] = [{"name": "c", "ply": "p0", "point": [120.0, 0.0]}]
    r = run_scene(validate(d, "slide.toml"), output=tmp_path, log=lambda *a, **k: None)
    u_end = r["probes"]["c"]["displacement"][0]
    slip_ref = 0.5 * g * (np.sin(theta) - mu * np.cos(theta)) * t_end ** 2
    print(f"tan θ/μ = {slope}: u = {u_end:.4g} mm, incline reference {slip_ref:.4g} mm")
    if slope < 1:
        # stick: only the tangential penalty spring's stretch m g sin θ / k_t ≪ 1 µm
        assert abs(u_end) < 1e-3 * 0.5 * g * np.sin(theta) * t_end ** 2, u_end
        assert r["contact"]["friction_dissipation"] < 1e-6 * 1600 * 6.3e-10 * g * 1.0
    else:
        assert u_end == pytest.approx(slip_ref, rel=0.03), (u_end, slip_ref)
        # dissipation = μ N × slip (N = m g cos θ, the whole ply)
        m = 1600.0 * 6.3e-10
        assert r["contact"]["friction_dissipation"] == pytest.approx(
            mu * m * g * np.cos(theta) * slip_ref, rel=0.05)


def test_meshed_and_analytic_punch_form_alike(tmp_path):
    """The same single-ply forming run (12 mm stroke in 0.04 s) with the exact tool primitives
    and with the gmsh surfaces of meshes/hemisphere_tooling.py (2.5 mm triangles, closest-point
    search; within O(h²) ≈ 0.02 mm of the exact surfaces, tests/test_tools.py). Stated
    tolerance: the punch work (∫ F du, the integral result of the forming) within 2 %, every
    node within 0.25 mm (2 % of the stroke) and the shear field within 0.3° of the analytic
    run; the two runs are not identical (the search really ran on the facets). Peak forces are
    not compared: this membrane ply (no bending) is hit dynamically and the impact peaks depend
    on the facets."""
    pytest.importorskip("gmsh")
    runs = {}
    for rep in ("analytic", "mesh"):
        d = one_ply_over_punch(size=160.0, h=10.0, end_time=0.04)
        d["tooling"]["representation"] = rep
        # sharp holder edge: a 5 mm fillet faceted at 2.5 mm moves the edge nodes' shear by
        # 0.4°; the faceting error itself is measured in tests/test_tools.py
        d["tooling"]["holder_fillet_radius"] = 0.0
        if rep == "mesh":
            d["tooling"]["mesh_size"] = 2.5
        scene = validate(d, str(tmp_path / f"{rep}.toml"))
        solver = prepare(scene, MPI.COMM_SELF, log=lambda *a, **k: None)
        res = solver.run(None)
        st = solver.plies[0]
        runs[rep] = (st.ply.x[:st.n3].copy(), np.degrees(st.gamma.copy()),
                     res.contact["tools"]["punch"]["final"]["work"])
    (xa, ga, wa), (xm, gm, wm) = runs["analytic"], runs["mesh"]
    print(f"max |Δx| = {np.abs(xa - xm).max():.3g} mm, max |Δγ| = {np.abs(ga - gm).max():.3g}° "
          f"(max γ {np.abs(ga).max():.3g}°), punch work {wa:.4g} / {wm:.4g} N·mm")
    assert np.abs(ga).max() > 1.0 and wa > 0.0          # the punch formed the ply
    assert wm == pytest.approx(wa, rel=0.02)
    assert 0 < np.abs(xa - xm).max() < 0.25
    assert np.abs(ga - gm).max() < 0.3


@pytest.mark.parametrize("factor, stable", [(0.5, True), (0.98, True), (3.0, False)])
def test_contact_penalty_sweep_on_a_pressed_stack(tmp_path, monkeypatch, factor, stable):
    """Penalty sweep on a 3-ply stack pressed by a 200 N holder, at solver.time_step_safety
    0.7: α_tool + 4 α_ply = factor · 4(1 − s²). At and below the bound the run is stable and
    penetration stays below 5 % of the ply; at 3x the bound (the scene check bypassed) the
    stiffest contact mode is beyond ωΔt = 2 and the run blows up — the bound is what keeps the
    step, not a margin taken for comfort."""
    from fenicsx_drape.physics.contact import model as C
    from fenicsx_drape.errors import SolverError

    s = 0.7
    bound = 4.0 * (1.0 - s * s)
    a_tool, a_ply = factor * bound * 0.4, factor * bound * 0.15     # 0.4 + 4·0.15 = 1
    if factor > 1.0:
        monkeypatch.setattr(C, "penalty_bound", lambda safety: 1e9)
    d = flat_under_holder(3, force=200.0)
    d["solver"].update(time_step_safety=s, end_time=0.002)
    d["contact"] = {"alpha_tool": min(a_tool, 4.0), "alpha_ply": min(a_ply, 1.0)}
    d["tooling"]["holder"]["ramp_time"] = 0.0002
    scene = validate(d, "sweep.toml")
    if stable:
        r = run_scene(scene, output=tmp_path, log=lambda *a, **k: None)
        assert r["contact"]["max_penetration"] < 0.05 * 1.3
        assert abs(r["energies"]["balance_error"]) < 0.02
    else:
        with pytest.raises(SolverError, match="non-finite|energy|area|strain"):
            run_scene(scene, output=tmp_path, log=lambda *a, **k: None)
