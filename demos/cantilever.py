# ---
# jupyter:
#   jupytext:
#     formats: py:light
#     text_representation:
#       extension: .py
#       format_name: light
#       format_version: '1.5'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# # The cantilever (Peirce) bending test of a fabric
#
# A strip of fabric slid over the edge of a table bends under its own weight. Peirce (1930)
# turned this into the standard bending test of textiles: push the strip out until the chord
# from the table edge to the tip makes 41.5° with the horizontal; then the *bending length*
# $c$ is half the overhang $l$, and the bending stiffness per unit width is
#
# $$
# D = \rho_A\, g\, c^3, \qquad c = l/2 .
# $$
#
# This demo runs the simulated Peirce test for the fabric G1151 in both yarn directions and
# recovers $D$ from the simulated 41.5° overhang. It shows how to:
#
# - change a scene programmatically (key overrides and added probes) before running it,
# - read probe positions from the results dictionary,
# - compare the shapes with the heavy elastica, solved below in a few lines of scipy.
#
# The bending model of fenicsx-drape is independent of the membrane (docs/method.md §4):
# P2 shells, curvature $\kappa_{\alpha\beta} = n \cdot x_{,\alpha\beta}$, moments updated in
# the fibre frames from the curvature increment with the bending stiffnesses $D_{11}$ (warp)
# and $D_{22}$ (weft), not from the membrane stiffness (textile bending is not
# $E h^3/12$), and C0 interior-penalty terms on the element edges.
#
# ## Running it
#
# ```
# .venv/bin/python demos/cantilever.py                # a minute or two on one core
# mpirun -n 2 .venv/bin/python demos/cantilever.py   # the same on 2 ranks
# .venv/bin/python demos/cantilever.py --quick       # two overhangs per direction, seconds
# ```
#
# It writes results/cantilever_demo/ (or `--output DIR`): one result directory per run,
# summary.json and cantilever.png.

# +
import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no windows
import matplotlib.pyplot as plt
import numpy as np
from mpi4py import MPI
from scipy.integrate import solve_bvp
from scipy.optimize import brentq

from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import ProbeSpec, load_scene

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()  # a notebook runs in demos/
parser = argparse.ArgumentParser(description="simulated Peirce cantilever test against the heavy elastica")
parser.add_argument("--quick", action="store_true", default=os.environ.get("DRAPE_DEMO_QUICK") == "1",
                    help="two overhangs per direction (also DRAPE_DEMO_QUICK=1): checks that the demo runs")
parser.add_argument("--output", "-o", default=None, help="output directory")
args = parser.parse_args([] if "ipykernel" in sys.modules else None)
comm = MPI.COMM_WORLD
if args.output:
    out = Path(args.output)
elif args.quick:
    out = Path(comm.bcast(tempfile.mkdtemp(prefix="cantilever_demo_") if comm.rank == 0 else None))
else:
    out = HERE.parent / "results" / "cantilever_demo"
# -

# ## The heavy elastica
#
# Behind Peirce's rule is the heavy elastica: a strip of arc length $L$, clamped
# horizontally, with weight $q = \rho_A g$ per unit area, takes the slope angle $\theta(s)$
# (downwards) that satisfies
#
# $$
# D\,\theta'' = -q\,(L - s)\cos\theta, \qquad \theta(0) = 0, \quad \theta'(L) = 0,
# \qquad x' = \cos\theta, \quad z' = -\sin\theta .
# $$
#
# With $t = s/L$ its shape depends only on $\kappa = \rho_A g L^3 / D$:
# $\theta_{tt} = -\kappa (1 - t) \cos\theta$. `solve_bvp` solves it, starting from the flat
# strip and continuing in $\kappa$:


# +
def heavy_elastica(kappa, n=101):
    """Solution (θ, θ', x/L, z/L) of the dimensionless heavy elastica, callable in t = s/L."""
    t = np.linspace(0.0, 1.0, n)
    y = np.vstack([np.zeros(n), np.zeros(n), t, np.zeros(n)])
    for k in np.geomspace(min(1.0, kappa), kappa, 5):
        sol = solve_bvp(lambda t, y: np.vstack([y[1], -k * (1 - t) * np.cos(y[0]),
                                                np.cos(y[0]), -np.sin(y[0])]),
                        lambda a, b: np.array([a[0], b[1], a[2], a[3]]), t, y, tol=1e-8)
        t, y = sol.x, sol.y
    assert sol.success, sol.message
    return sol.sol


def chord_angle(kappa):
    """Angle (degrees) below the horizontal of the chord from the clamp to the tip."""
    tip = heavy_elastica(kappa)(1.0)
    return float(np.degrees(np.arctan2(-tip[3], tip[2])))


kappa_peirce = brentq(lambda k: chord_angle(k) - 41.5, 4.0, 16.0, xtol=1e-10)
if comm.rank == 0:
    print(f"elastica: chord at 41.5° for κ = {kappa_peirce:.4f} (Peirce's rule: (l/c)³ = 8)")
# -

# The chord reaches 41.5° at $\kappa \approx 8.004$: Peirce's $(l/c)^3 = 8$, so
# $D = \rho_A g\, l^3/8$ reads the stiffness from the overhang to 0.05 %.
#
# ## The scenes
#
# demos/cantilever_warp.toml and demos/cantilever_weft.toml: a strip 150 mm long and 25 mm
# wide, clamped in position and slope at $X = 0$, under gravity along $-z$, damped to static
# equilibrium (mass-proportional damping near the critical value of the lowest bending mode:
# dynamic relaxation). The yarn tension stiffness is scaled down in those scenes (stated
# there) so that the explicit step is set by bending, not by tension waves. The fabric's
# values come from the scenes:

scenes = {direction: HERE / f"cantilever_{direction}.toml" for direction in ("warp", "weft")}
base = {direction: load_scene(path) for direction, path in scenes.items()}
fabric = {d: s.materials[s.plies[0].material] for d, s in base.items()}
D_input = {"warp": fabric["warp"].D11, "weft": fabric["weft"].D22}
rho = {d: m.areal_density for d, m in fabric.items()}
g = {d: float(np.linalg.norm(s.gravity)) for d, s in base.items()}
L_scene, width = base["warp"].plies[0].size
if comm.rank == 0:
    for d in scenes:
        print(f"{d}: D = {D_input[d]} N·mm, ρ_A = {rho[d]:.3g} t/mm², g = {g[d]:g} mm/s²")

# ## One simulated overhang
#
# For an overhang $L$ the strip's length, the tip probe and 20 probes along the midline change;
# the scenes are tuned for $L$ = 150 mm, and the lowest bending frequency scales as $1/L^2$,
# so the near-critical damping scales as $1/L^2$ and the settling time as $L^2$.


def run(direction, L, mesh_size):
    s0 = base[direction]
    scene = load_scene(scenes[direction], [
        f"ply.0.size=[{L}, {width}]", f"ply.0.mesh.size={mesh_size}", "output.frames=0",
        "solver.progress_interval=0", f"probe.tip.point=[{L}, {width / 2}]",
        f"solver.damping={s0.solver.damping * (L_scene / L) ** 2!r}",
        f"solver.end_time={s0.solver.end_time * (L / L_scene) ** 2!r}"])
    scene.probes = [ProbeSpec(f"s{j}", scene.plies[0].name, (L * j / 20.0, width / 2))
                    for j in range(1, 21)]
    r = run_scene(scene, output=out / f"{direction}_{L:.0f}", log=lambda *a, **k: None)
    mid = np.array([[0.0, 0.0]] + [[r["probes"][f"s{j}"]["position"][0], r["probes"][f"s{j}"]["position"][2]]
                                   for j in range(1, 21)])
    return {"L": L, "midline": mid, "chord_deg": float(np.degrees(np.arctan2(-mid[-1, 1], mid[-1, 0]))),
            "steps": r["steps"], "wall_time_s": r["solver_wall_time_s"]}


# ## The simulated Peirce test
#
# For each direction: the overhang $l_0$ at which Peirce's rule puts the 41.5° chord
# ($\kappa = 8$ with the input $D$), runs at overhangs around it, the chord angle against
# $l$, and the overhang $l_{41.5}$ at 41.5° by linear interpolation; then
# $D = \rho_A g (l_{41.5}/2)^3$. In quick mode two overhangs per direction on a coarser
# lattice (12.5 mm instead of 10 mm, P2).

mesh = 12.5 if args.quick else 10.0
factors = (0.96, 1.04) if args.quick else (0.94, 0.98, 1.02, 1.06)
summary, runs = {}, {}
for direction in scenes:
    q_over_D = rho[direction] * g[direction] / D_input[direction]
    l0 = (8.0 / q_over_D) ** (1.0 / 3.0)
    res = runs[direction] = [run(direction, round(f * l0, 1), mesh) for f in factors]
    ls = np.array([r["L"] for r in res])
    angles = np.array([r["chord_deg"] for r in res])
    l_peirce = float(np.interp(41.5, angles, ls))
    D_recovered = rho[direction] * g[direction] * (l_peirce / 2.0) ** 3
    # the same reading applied to the exact elastica at the same overhangs: what is left of
    # the error comes from the procedure (interpolation, κ = 8), not from the simulation
    exact = np.array([chord_angle(q_over_D * L ** 3) for L in ls])
    D_elastica = rho[direction] * g[direction] * (np.interp(41.5, exact, ls) / 2.0) ** 3
    summary[direction] = {
        "D_input": D_input[direction], "overhang_at_41.5deg_mm": l_peirce,
        "D_recovered": D_recovered, "relative_error": D_recovered / D_input[direction] - 1,
        "chord_angles_deg": dict(zip(map(float, ls), map(float, angles))),
        "elastica_chord_angles_deg": dict(zip(map(float, ls), map(float, exact))),
        "D_recovered_from_elastica": D_elastica,
        "wall_time_s": sum(r["wall_time_s"] for r in res)}
    if comm.rank == 0:
        print(f"{direction}: 41.5° at l = {l_peirce:.1f} mm → D = {D_recovered:.3f} N·mm "
              f"(input {D_input[direction]}, {100 * summary[direction]['relative_error']:+.2f} %; "
              f"the same reading of the exact elastica: {D_elastica:.3f} N·mm)")
if comm.rank == 0:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))

# ## The answer: midlines against the elastica

if comm.rank == 0:
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for a, direction in zip(ax, scenes):
        q_over_D = rho[direction] * g[direction] / D_input[direction]
        for r, colour in zip(runs[direction], ("C0", "C1", "C2", "C3")):
            shape = heavy_elastica(q_over_D * r["L"] ** 3)(np.linspace(0.0, 1.0, 201))
            a.plot(r["L"] * shape[2], r["L"] * shape[3], "k-", lw=1)
            a.plot(r["midline"][:, 0], r["midline"][:, 1], "o", color=colour, ms=3,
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
    fig.suptitle(f"Peirce cantilever, {base['warp'].plies[0].material} "
                 "(markers: fenicsx-drape; lines: heavy elastica)")
    fig.tight_layout()
    fig.savefig(out / "cantilever.png", dpi=110)
    print(f"written {out}")

# With four overhangs per direction on the 10 mm P2 lattice the simulated Peirce test
# recovers $D_{11}$ = 10.520 N·mm (+0.19 %) and $D_{22}$ = 4.316 N·mm (+0.37 %). The same
# reading of the exact elastica at the same overhangs gives 10.512 and 4.305 N·mm (+0.11 %
# and +0.12 %: the linear interpolation between overhangs and Peirce's rounding of $\kappa$ to
# 8); the rest, 0.08 % and 0.25 %, is the simulation's: on this lattice the strip bends a
# little less than the elastica (its tip deflection at $L$ = 150 mm is 0.08 % and 0.16 %
# short, docs/verification.md).
