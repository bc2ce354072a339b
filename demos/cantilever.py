# # The cantilever (Peirce) bending test of a fabric
#
# A strip of fabric slid over the edge of a table bends under its own weight. Peirce (1930)
# turned this into the standard bending test of textiles: push the strip out until the chord
# from the table edge to the tip makes 41.5° with the horizontal; then the *bending length*
# c is half the overhang l, and the bending stiffness per unit width is
#
#     D = ρ_A g c³,     c = l/2.
#
# Behind the rule is the heavy elastica: a strip of arc length L, clamped horizontally, with
# weight q = ρ_A g per unit area, satisfies D θ'' = −q (L − s) cos θ, θ(0) = 0, θ'(L) = 0.
# Its shape depends only on κ = ρ_A g L³/D, and the chord angle reaches 41.5° at κ ≈ 8.00
# (tests/references.py solves the ODE with scipy; DESIGN §8). So D = ρ_A g l³/8 = ρ_A g (l/2)³.
#
# This demo runs the simulated Peirce test for G1151 in both yarn directions (warp,
# D11 = 10.5 N·mm; weft, D22 = 4.3 N·mm) with the independent bending of fenicsx-drape:
# P2 shells, curvature κ = n·x,αβ, moments updated in the fibre frames from the curvature
# increment with D11, D22 (not from the membrane stiffness: textile bending is not E h³/12),
# C0 interior-penalty edges (DESIGN §4). It then recovers D from the simulated 41.5° overhang
# and plots the midlines against the elastica.
#
# Run: `.venv/bin/python demos/cantilever.py` (a few minutes; `--quick` for a coarse version).

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from references import heavy_elastica, peirce_chord_angle  # noqa: E402

from fenicsx_drape.run import run_scene  # noqa: E402
from fenicsx_drape.scene import ProbeSpec, load_scene  # noqa: E402

parser = argparse.ArgumentParser()
parser.add_argument("--quick", action="store_true", help="two overhangs per direction, coarse mesh")
args = parser.parse_args()
out = ROOT / "results" / "cantilever_demo"
G = 9810.0

# ## The scenes
#
# demos/cantilever_warp.toml and demos/cantilever_weft.toml: a 25 mm wide strip, clamped in
# position and slope at X = 0, gravity −z, damped to static equilibrium (mass-proportional
# damping near the critical value of the lowest bending mode: dynamic relaxation). The yarn
# tension stiffness is scaled down in those scenes (stated there) so that the step is set by
# bending, not by tension waves; tests/test_cantilever.py shows the tip does not depend on it.
#
# For the Peirce test we vary the overhang L around the value where κ = 8, and put probes
# along the midline.


def run(direction, L, mesh_size):
    scene = load_scene(ROOT / "demos" / f"cantilever_{direction}.toml",
                       [f"ply.0.size=[{L}, 25.0]",
                        f"ply.0.mesh.size={mesh_size}", "output.frames=0",
                        "solver.progress_interval=0", f"probe.tip.point=[{L}, 12.5]",
                        ])
    # the scenes are tuned for L = 150 mm; the lowest bending frequency scales as 1/L², so do
    # the near-critical damping and the settling time
    scene.solver.damping *= (150.0 / L) ** 2
    scene.solver.end_time *= (L / 150.0) ** 2
    ply = scene.plies[0]
    scene.probes = [ProbeSpec(f"s{j}", ply.name, (L * j / 20.0, 12.5)) for j in range(1, 21)]
    r = run_scene(scene, output=out / f"{direction}_{L:.0f}", log=lambda *a, **k: None)
    mid = np.array([[0.0, 0.0]] + [[r["probes"][f"s{j}"]["position"][0],
                                    r["probes"][f"s{j}"]["position"][2]] for j in range(1, 21)])
    m = scene.materials[ply.material]
    D = m.D11 if direction == "warp" else m.D22
    return {"L": L, "midline": mid, "D": D, "rho": m.areal_density,
            "chord_deg": float(np.degrees(np.arctan2(-mid[-1, 1], mid[-1, 0]))),
            "steps": r["steps"], "wall_time_s": r["solver_wall_time_s"]}


# ## Simulated Peirce test
#
# For each direction: the overhang l₀ with κ = 8 from the nominal D, runs at overhangs
# around it, the chord angle against l, and the overhang at 41.5° by interpolation.

summary = {}
runs = {}
mesh = 10.0
for direction, D_nominal in (("warp", 10.5), ("weft", 4.3)):
    l0 = (8.0 * D_nominal / (6.3e-10 * G)) ** (1.0 / 3.0)
    factors = (0.96, 1.04) if args.quick else (0.94, 0.98, 1.02, 1.06)
    res = [run(direction, round(f * l0, 1), mesh) for f in factors]
    runs[direction] = res
    ls = np.array([r["L"] for r in res])
    angles = np.array([r["chord_deg"] for r in res])
    l_peirce = float(np.interp(41.5, angles, ls))
    D_recovered = res[0]["rho"] * G * (l_peirce / 2.0) ** 3
    summary[direction] = {"D_input": D_nominal, "overhang_at_41.5deg_mm": l_peirce,
                          "D_recovered": D_recovered, "relative_error": D_recovered / D_nominal - 1,
                          "chord_angles_deg": dict(zip(map(float, ls), map(float, angles))),
                          "elastica_chord_angles_deg": {
                              float(L): float(peirce_chord_angle(res[0]["rho"] * G * L ** 3 / D_nominal))
                              for L in ls},
                          "wall_time_s": sum(r["wall_time_s"] for r in res)}
    print(f"{direction}: 41.5° at l = {l_peirce:.1f} mm → D = {D_recovered:.3f} N·mm "
          f"(input {D_nominal}, {100 * (D_recovered / D_nominal - 1):+.2f} %)")

out.mkdir(parents=True, exist_ok=True)
(out / "summary.json").write_text(json.dumps(summary, indent=1))

# ## Midlines against the elastica

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
for a, direction in zip(ax, ("warp", "weft")):
    for r, c in zip(runs[direction], ("C0", "C1", "C2", "C3")):
        ref = heavy_elastica(r["L"], r["rho"] * G / r["D"])
        a.plot(ref["x"], ref["z"], "k-", lw=1)
        a.plot(r["midline"][:, 0], r["midline"][:, 1], "o", color=c, ms=3,
               label=f"L = {r['L']:.0f} mm, chord {r['chord_deg']:.1f}°")
    a.plot([0, 300], [0, -300 * np.tan(np.radians(41.5))], "k:", lw=0.8, label="41.5° chord")
    a.set_xlim(0, 260)
    a.set_ylim(-200, 10)
    a.set_aspect("equal")
    a.set_title(f"{direction}: D recovered {summary[direction]['D_recovered']:.3f} N·mm "
                f"(input {summary[direction]['D_input']})")
    a.set_xlabel("x [mm]")
    a.set_ylabel("z [mm]")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)
fig.suptitle("Peirce cantilever, G1151 (markers: fenicsx-drape; lines: heavy elastica)")
fig.tight_layout()
fig.savefig(out / "cantilever.png", dpi=110)
print(f"written {out}")
