"""solver.yarn_tension = "implicit" through the real solver (solver/tension_step.py,
docs/implicit-tension.md).

References, none of them the code under test: the closed-form force F = C11 w ε of a warp strip
pulled by a clamp (N11 = C11 ε across the width, no coupling to the weft), the same pull run
with the explicit tension, and the heavy elastica of a hanging cantilever
(tests/references.py). Both implicit runs take a step at least 20 times the explicit tension
bound. Also the bad inputs of the new keys.
"""

import h5py
import numpy as np
import pytest

from references import heavy_elastica
from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import ProbeSpec, SceneError, load_scene

G = 9810.0
C11 = 1e4                    # N/mm, G1151 unscaled
L_PULL, W_PULL = 100.0, 20.0
STRAIN = 1e-4

PULL = f"""
[scene]
name = "warp_pull"

[material.G1151]
areal_density = 6.3e-10
thickness = 1.3
C11 = {C11}
C22 = {C11}
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]

[[ply]]
name = "strip"
material = "G1151"
size = [{L_PULL}, {W_PULL}]
origin = [0.0, 0.0]
warp_angle = 0.0
mesh = {{ kind = "aligned", size = 10.0, degree = 1 }}

[[clamp]]
name = "fixed"
ply = "strip"
box = {{ xmin = -1.0, xmax = 0.01 }}
displacement = [0.0, 0.0, 0.0]

[[clamp]]
name = "pulled"
ply = "strip"
box = {{ xmin = {L_PULL - 0.01}, xmax = {L_PULL + 1.0} }}
displacement = [{STRAIN * L_PULL}, 0.0, 0.0]
ramp = "smooth"
ramp_time = 0.02

[solver]
end_time = 0.04
damping = 100.0

[output]
frames = 0
"""

QUIET = ["solver.progress_interval=0"]


def pull(tmp_path, scheme):
    path = tmp_path / "pull.toml"
    path.write_text(PULL)
    scene = load_scene(str(path), [*QUIET, f'solver.yarn_tension="{scheme}"'])
    return run_scene(scene, output=tmp_path / scheme, log=lambda *a, **k: None)


def test_warp_pull_force(tmp_path):
    """The pulled clamp's static force: implicit = explicit = C11 W ε (the membrane's log
    strain differs from the implicit segments' engineering strain by ε/2 = 5e-5), the implicit
    one at a step ≥ 20 × the explicit tension bound; the balance closes, its dissipation ≥ 0."""
    ref = C11 * W_PULL * STRAIN
    implicit = pull(tmp_path, "implicit")
    explicit = pull(tmp_path, "explicit")
    f_imp = implicit["reactions"]["pulled"][0]
    f_exp = explicit["reactions"]["pulled"][0]
    print(f"F closed form {ref:.6g}, implicit {f_imp:.6g} ({implicit['steps']} steps), "
          f"explicit {f_exp:.6g} ({explicit['steps']} steps)")
    assert abs(f_imp / ref - 1.0) < 1e-3
    assert abs(f_exp / ref - 1.0) < 1e-3
    assert abs(f_imp / f_exp - 1.0) < 1e-3
    info = implicit["time_step_info"]
    assert implicit["time_step"] >= 20.0 * info["yarn_tension"]["explicit_critical"]
    assert implicit["steps"] * 20 <= explicit["steps"]
    assert info["yarn_tension"]["strip"]["unconverged"] == 0
    e = implicit["energies"]
    assert abs(e["balance_error"]) < 1e-6
    # the stored energy ½ F²/(C11 W / L) at the end, the scheme's loss not negative
    assert e["yarn_tension_energy"] == pytest.approx(0.5 * ref ** 2 * L_PULL / (C11 * W_PULL),
                                                     rel=2e-3)
    assert e["yarn_tension_dissipation"] >= -1e-9 * e["yarn_tension"]
    # the cost: the implicit run's tension solves a part of their own, the explicit run none
    assert implicit["performance"]["breakdown_ns"]["yarn_tension"] > 0.0
    assert explicit["performance"]["breakdown_ns"]["yarn_tension"] == 0.0


def last_frame(h5_path, field):
    """The values of ``field`` at the last frame of an XDMF HDF5 file."""
    with h5py.File(h5_path, "r") as f:
        group = f["Function"][field]
        key = max(group, key=lambda k: float(k.replace("_", ".")))
        return group[key][()]


def test_warp_pull_tension_in_the_outputs(tmp_path):
    """The implicit tension is in the law's N where the outputs read it: the XDMF ``N`` of
    every cell of the pulled strip is N_warp = C11 ε = F/W (the closed form; the clamp's
    reaction over the width), N_weft = 0, and results.json's tension range says the same.
    Writing it there leaves the run unchanged: with frames and without, the reactions and
    energies are equal bit for bit (the explicit membrane never sees it)."""
    path = tmp_path / "pull.toml"
    path.write_text(PULL)
    ref = C11 * STRAIN
    runs = {}
    for frames in (0, 3):
        scene = load_scene(str(path), [*QUIET, 'solver.yarn_tension="implicit"',
                                       f"output.frames={frames}"])
        runs[frames] = run_scene(scene, output=tmp_path / f"frames{frames}",
                                 log=lambda *a, **k: None)
    r = runs[3]
    N = last_frame(tmp_path / "frames3" / "strip.h5", "N").reshape(-1, 3)
    print(f"N_warp {N[:, 0].min():.6g} .. {N[:, 0].max():.6g} N/mm, closed form {ref:.6g}")
    assert np.abs(N[:, 0] / ref - 1.0).max() < 1e-3
    assert np.abs(N[:, 1]).max() < 1e-3 * ref
    F = r["reactions"]["pulled"][0]
    assert np.abs(N[:, 0] / (F / W_PULL) - 1.0).max() < 1e-3
    rng = r["time_step_info"]["yarn_tension"]["strip"]["tension_range"]
    assert rng["warp"] == pytest.approx([ref, ref], rel=1e-3)
    assert max(abs(v) for v in rng["weft"]) < 1e-3 * ref
    assert runs[0]["reactions"] == runs[3]["reactions"]
    assert runs[0]["energies"] == runs[3]["energies"]


def test_hanging_cantilever(tmp_path):
    """The P1 G1151 warp cantilever (10 mm lattice, yarn bending, real C11) with implicit
    tension: the tip within 1 % of the heavy elastica (coarse: the hinges' O(h²) error) at a
    step ≥ 20 × the explicit tension bound, which the time-step report names."""
    L, W = 150.0, 40.0
    scene = load_scene("demos/cantilever_warp.toml", [
        *QUIET, "output.frames=0", "solver.tension_stiffness_scaling=1.0",
        'ply.0.mesh={kind = "aligned", size = 10.0, degree = 1, diagonals = "centre"}',
        f"ply.0.size=[{L}, {W}]", "solver.damping=40.0", "solver.end_time=0.5",
        'solver.yarn_tension="implicit"'])
    scene.probes = [ProbeSpec("tip", "strip", (L, W / 2))]
    lines = []
    r = run_scene(scene, output=tmp_path / "cantilever", log=lambda *a, **k: lines.append(a))
    m = scene.materials["G1151"]
    ref = heavy_elastica(L, m.areal_density * G / m.D11, n=1001)["delta_over_L"]
    delta = -r["probes"]["tip"]["displacement"][2] / L
    err = delta / ref - 1.0
    info = r["time_step_info"]
    print(f"tip error {err:.4%}, step {r['time_step']:.4g} s, explicit tension bound "
          f"{info['yarn_tension']['explicit_critical']:.4g} s")
    assert abs(err) < 0.01
    assert r["time_step"] >= 20.0 * info["yarn_tension"]["explicit_critical"]
    assert "membrane shear" in info["limited_by"] or "bending" in info["limited_by"]
    assert any("implicit yarn tension" in str(a) for a in lines)
    e = r["energies"]
    assert abs(e["balance_error"]) < 1e-6
    assert e["kinetic"] < 1e-6 * e["bending"]


C12_G1151 = [0.088, -0.83, 2.92, -4.01, 2.03]      # N/mm, in |γ| (rad)


def bias(tmp_path, pull_mm):
    scene = load_scene("demos/bias_extension.toml", [
        *QUIET, "output.frames=0", 'solver.yarn_tension="implicit"', "ply.0.mesh.size=5.0",
        f"clamp.moving.displacement=[{pull_mm}, 0.0, 0.0]"])
    lines = []
    r = run_scene(scene, output=tmp_path / f"bias{pull_mm}",
                  log=lambda *a, **k: lines.append(" ".join(map(str, a))))
    return r, lines


def test_bias_extension_step_follows_the_shear_stiffness(tmp_path):
    """With the tension implicit the step is the shear's, and it follows the largest C12 the
    ply has reached. G1151's C12(|γ|) falls from 0.088 N/mm at 0 and comes back to it only at
    γ* ≈ 47° (the root of C12(γ) = C12(0), found here by numpy): a bias extension pulled
    25 mm (zone A ≈ 34°) keeps its first step, one pulled 35 mm (≈ 55°) lowers it, every time
    limited by the membrane shear, each step below the last, and the last critical step at
    most √(C12(0)/max C12 over [0, γ_reached]) of the first (the stiffer shear; the thinner
    sheared cells lower it further). The explicit tension's bound stays reported apart."""
    roots = np.polynomial.polynomial.polyroots(np.array(C12_G1151) - [C12_G1151[0], 0, 0, 0, 0])
    g_star = min(r.real for r in roots if abs(r.imag) < 1e-12 and 0.1 < r.real < np.pi / 3)
    low, _ = bias(tmp_path, 25.0)
    assert low["time_step_info"]["changes"] == []
    assert low["time_step_info"]["yarn_tension"]["specimen"]["gamma_reached_deg"] < \
        np.degrees(g_star)
    r, lines = bias(tmp_path, 35.0)
    info = r["time_step_info"]
    changes = info["changes"]
    reached = np.radians(info["yarn_tension"]["specimen"]["gamma_reached_deg"])
    print(f"gamma* {np.degrees(g_star):.1f} deg, reached {np.degrees(reached):.1f} deg, "
          f"{len(changes)} changes, critical {info['critical']:.4g} -> "
          f"{changes[-1]['critical'] if changes else None}")
    assert reached > g_star
    assert len(changes) >= 2
    assert all("membrane shear" in c["limited_by"] for c in changes)
    assert "membrane shear" in info["limited_by"]
    steps = [info["initial_time_step"]] + [c["time_step"] for c in changes]
    assert all(b < a for a, b in zip(steps, steps[1:]))
    g = np.linspace(0.0, reached, 2001)
    c12_reached = np.polynomial.polynomial.polyval(g, C12_G1151).max()
    assert changes[-1]["critical"] <= info["critical"] * np.sqrt(C12_G1151[0] / c12_reached)
    assert info["yarn_tension"]["explicit_critical"] < 0.01 * changes[-1]["critical"]
    assert sum("limited by membrane shear" in line for line in lines) == len(changes) + 1
    assert abs(r["energies"]["balance_error"]) < 1e-6


@pytest.mark.parametrize("override, match", [
    ('solver.yarn_tension="semi"', "yarn_tension"),
    ("solver.yarn_tension_tolerance=0.0", "yarn_tension_tolerance"),
    ("solver.yarn_tension_max_sweeps=0", "yarn_tension_max_sweeps"),
    ('solver.yarn_tension_max_sweeps="ten"', "yarn_tension_max_sweeps"),
    ("solver.yarn_tension_contact_rounds=-1", "yarn_tension_contact_rounds"),
    ("solver.yarn_tension_contact_rounds=2.5", "yarn_tension_contact_rounds"),
])
def test_bad_keys(override, match):
    with pytest.raises(SceneError, match=match):
        load_scene("demos/cantilever_warp.toml", ["ply.0.mesh.degree=1", override])


def test_defaults_and_lattice_only():
    """Explicit by default; implicit refused off the P1 aligned lattice, with the reason."""
    s = load_scene("demos/cantilever_warp.toml")
    assert (s.solver.yarn_tension, s.solver.yarn_tension_tolerance,
            s.solver.yarn_tension_max_sweeps, s.solver.yarn_tension_contact_rounds) == (
        "explicit", 1e-7, 50, 0)
    with pytest.raises(SceneError, match="degree = 1"):
        load_scene("demos/cantilever_warp.toml", ['solver.yarn_tension="implicit"'])
    with pytest.raises(SceneError, match="aligned"):
        load_scene("demos/bias_extension.toml", [
            'solver.yarn_tension="implicit"',
            'ply.0.mesh={kind = "unstructured", size = 10.0, degree = 1}'])
