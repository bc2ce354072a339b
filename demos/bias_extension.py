# # Bias extension of a woven fabric
#
# The bias-extension test pulls a rectangular specimen whose yarns run at ±45° to the load.
# It is the standard experiment for the in-plane shear behaviour of a dry woven reinforcement,
# and it is the first verification of fenicsx-drape: the explicit solver with the objective
# fibre-frame hypoelastic membrane law (shared/DESIGN.md §3) must reproduce the force that the
# law predicts, without the membrane locking that unaligned triangles suffer (§5).
#
# Run it with `.venv/bin/python demos/bias_extension.py` (about 5 minutes on 2 cores; add
# `--quick` for a 1-minute version on coarser meshes). It writes
# `results/bias_extension_demo/summary.json` and two plots.
#
# ## The three-zone kinematics
#
# With H×W = 150×50 mm and inextensible yarns, the specimen splits into three zones:
# zone A in the middle (both yarn families free, shear γ_A), zones B (one family clamped,
# shear γ_A/2) and the zones C next to the clamps (no shear). For a clamp displacement d and
# L₀ = H − W,
#
#     γ_A = 90° − 2 acos((L₀ + d) / (√2 L₀)).
#
# If T(γ) is the shear torque per reference area, virtual work over the zone areas
# A_A = (2HW − 3W²)/2 and A_B = W² gives the force (DESIGN §8):
#
#     F dd = A_A T(γ_A) dγ_A + A_B T(γ_A/2) dγ_A/2.
#
# For the law of DESIGN §3 under pure shear, T(γ) = cos γ ∫₀^γ C12. The reference functions
# live in tests/references.py, independent of the solver; the test-suite uses the same ones.

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from references import bias_extension_force, bias_extension_gamma_A, c12_polynomial  # noqa: E402

from fenicsx_drape.run import run_scene  # noqa: E402

# ## The scene
#
# demos/bias_extension.toml holds the whole setup: G1151 (C11 = C22 = 10000 N/mm and the
# polynomial C12(|γ|)), one ply of 150×50 mm at warp angle 45° meshed with the fibre-aligned
# lattice (every triangle has its two legs along warp and weft), a fixed clamp on the left
# edge and a moving clamp on the right edge pulled 25 mm with a smooth step over 0.1 s. The
# loading time is long against the shear-wave transit (√(C12/ρ_A) ≈ 10 m/s over 150 mm,
# ≈ 15 ms), so the response is quasi-static; the solver reports the kinetic/internal energy
# ratio to prove it. We run that scene, and variants of it through `--set`-style overrides:
# P2 elements and an unstructured gmsh mesh.

parser = argparse.ArgumentParser()
parser.add_argument("--quick", action="store_true", help="coarser meshes, shorter run")
args = parser.parse_args()

H, W = 150.0, 50.0
C12 = [0.088, -0.83, 2.92, -4.01, 2.03]
out = ROOT / "results" / "bias_extension_demo"
scene = ROOT / "demos" / "bias_extension.toml"

size = 5.0 if args.quick else 2.5
cases = {
    "aligned P1": [f"ply.0.mesh.size={size}"],
    "aligned P2": [f"ply.0.mesh.size={2 * size}", "ply.0.mesh.degree=2"],
    "unstructured P1": [f"ply.0.mesh.size={size}", 'ply.0.mesh.kind="unstructured"'],
}
common = ["output.frames=10", "solver.progress_interval=20.0"]
if args.quick:
    common += ["material.G1151.C11=1000.0", "material.G1151.C22=1000.0"]

# ## Running
#
# `run_scene` validates the scene, meshes the ply, runs the explicit loop and writes
# results.json (probes, reactions, energies and their history) and an XDMF series per ply.

results = {}
for name, sets in cases.items():
    print(f"--- {name}")
    tag = name.replace(" ", "_")
    results[name] = run_scene(scene, overrides=common + sets, output=out / tag)


# ## Comparing with the reference
#
# The quasi-static force is the mean of the two clamps' reactions (the specimen's own inertia
# cancels to first order). The centre shear is reported beside γ_A: a first-gradient membrane
# lets the free yarns curve, so the exact centre shear is below the three-zone value (about
# 0.8 γ_A for a constant shear stiffness, DESIGN §8); the force, an energy quantity, is the
# robust reference.

def curves(res):
    h = res["history"]
    d = np.array([u[0] for u in h["clamp_displacement"]["moving"]])
    f = 0.5 * (np.array([r[0] for r in h["reactions"]["moving"]])
               - np.array([r[0] for r in h["reactions"]["fixed"]]))
    centre = np.array([abs(p["shear_angle_deg"]) for p in h["probes"]["centre"]])
    return d, f, centre


law = c12_polynomial(C12)
summary = {}
for name, res in results.items():
    d, f, centre = curves(res)
    gA = np.degrees(bias_extension_gamma_A(d, H, W))
    ref = bias_extension_force(d, H, W, law)
    sel = (gA >= 3.0) & (gA <= 30.0)
    at = lambda g: float(np.interp(g, gA, f / np.where(ref > 0, ref, np.nan)))  # noqa: E731
    summary[name] = {
        "force_ratio_3_to_30deg": [float(np.min(f[sel] / ref[sel])), float(np.max(f[sel] / ref[sel]))],
        "force_ratio_at_gamma_A": {g: at(g) for g in (10.0, 20.0, 30.0)},
        "centre_shear_over_gamma_A": {g: float(np.interp(g, gA, centre / np.maximum(gA, 1e-9)))
                                      for g in (10.0, 20.0, 30.0)},
        "cells": sum(p["cells"] for p in res["plies"].values()), "steps": res["steps"],
        "wall_time_s": res["solver_wall_time_s"],
        "kinetic_over_internal_end": res["energies"]["kinetic"] / res["energies"]["internal"],
        "energy_balance_error": res["energies"]["balance_error"],
    }
d_al, f_al, _ = curves(results["aligned P1"])
d_un, f_un, _ = curves(results["unstructured P1"])
summary["locking_factor_unstructured_over_aligned"] = {
    f"d={dd}": float(np.interp(dd, d_un, f_un) / np.interp(dd, d_al, f_al)) for dd in (5.0, 10.0, 20.0)}
out.mkdir(parents=True, exist_ok=True)
(out / "summary.json").write_text(json.dumps(summary, indent=1))
print(json.dumps(summary, indent=1))

# ## Plots
#
# Force and centre shear against the clamp displacement, with the three-zone references.

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

dd = np.linspace(0.0, 25.0, 200)
fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
ax[0].plot(dd, bias_extension_force(dd, H, W, law), "k-", lw=2, label="three-zone energy method")
for name, style in zip(results, ("C0--", "C1:", "C3-.")):
    d, f, centre = curves(results[name])
    ax[0].plot(d, f, style, label=name)
    ax[1].plot(d, centre, style, label=f"centre, {name}")
ax[1].plot(dd, np.degrees(bias_extension_gamma_A(dd, H, W)), "k-", lw=2, label="γ_A (three-zone)")
ax[0].set_xlabel("clamp displacement d [mm]")
ax[0].set_ylabel("force F [N]")
ax[0].set_ylim(0, 1.3 * bias_extension_force(25.0, H, W, law))
ax[1].set_xlabel("clamp displacement d [mm]")
ax[1].set_ylabel("shear angle [°]")
for a in ax:
    a.grid(alpha=0.3)
    a.legend(fontsize=8)
fig.suptitle("Bias extension, G1151, 150×50 mm, yarns ±45°")
fig.tight_layout()
fig.savefig(out / "bias_extension.png", dpi=110)
print(f"plots and summary in {out}")
