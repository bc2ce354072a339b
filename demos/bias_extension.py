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

# # Bias extension of a woven fabric
#
# The bias-extension test pulls a rectangular specimen whose yarns run at ±45° to the load.
# It is the standard experiment for the in-plane shear behaviour of a dry woven reinforcement,
# and the first verification of fenicsx-drape: the explicit solver with the objective
# fibre-frame membrane law (docs/method.md §3) must reproduce the force that the law
# predicts, and a fibre-aligned lattice must avoid the membrane locking that unaligned
# triangles suffer (docs/method.md §5). This demo shows how to:
#
# - run one scene in several variants through key overrides (element degree, mesh kind),
# - read the reactions and probes from the history of the results dictionary,
# - compare the force with the closed-form three-zone reference written out below.
#
# ## Running it
#
# ```
# .venv/bin/python demos/bias_extension.py                # about 8 minutes on one core
# mpirun -n 2 .venv/bin/python demos/bias_extension.py   # the same on 2 ranks
# .venv/bin/python demos/bias_extension.py --quick       # coarse lattices, seconds
# ```
#
# It writes results/bias_extension_demo/ (or `--output DIR`): one result directory per
# variant, summary.json and bias_extension.png.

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

from fenicsx_drape.run import run_scene
from fenicsx_drape.scene import load_scene

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()  # a notebook runs in demos/
parser = argparse.ArgumentParser(description="bias-extension test against the three-zone force")
parser.add_argument("--quick", action="store_true", default=os.environ.get("DRAPE_DEMO_QUICK") == "1",
                    help="coarse lattices (also DRAPE_DEMO_QUICK=1): checks that the demo runs")
parser.add_argument("--output", "-o", default=None, help="output directory")
args = parser.parse_args([] if "ipykernel" in sys.modules else None)
comm = MPI.COMM_WORLD
if args.output:
    out = Path(args.output)
elif args.quick:
    out = Path(comm.bcast(tempfile.mkdtemp(prefix="bias_extension_demo_") if comm.rank == 0 else None))
else:
    out = HERE.parent / "results" / "bias_extension_demo"
# -

# ## The scene
#
# demos/bias_extension.toml holds the whole setup: the fabric G1151 (yarn tension stiffness
# $C_{11} = C_{22}$ and the shear stiffness polynomial $C_{12}(|\gamma|)$), one ply of
# $H \times W$ = 150 × 50 mm at warp angle 45° on the fibre-aligned lattice (every triangle
# has its two legs along warp and weft), a fixed clamp on the left edge and a moving clamp on
# the right edge pulled by $d_{\max}$ = 25 mm with a smooth step over 0.1 s. The loading time
# is long against the shear-wave transit ($\sqrt{C_{12}/\rho_A} \approx$ 10 m/s over 150 mm,
# about 15 ms), so the response is quasi-static; the run reports the kinetic/internal energy
# ratio to show it. Everything the reference needs is read from the scene:

scene_file = HERE / "bias_extension.toml"
scene = load_scene(scene_file)
ply = scene.plies[0]
H, W = ply.size
fabric = scene.materials[ply.material]
C12 = np.polynomial.Polynomial(fabric.C12_polynomial)
d_max = next(c for c in scene.clamps if c.name == "moving").displacement[0]
if comm.rank == 0:
    print(f"{H:g} x {W:g} mm, C11 = {fabric.C11:g} N/mm, C12 = {C12.coef.tolist()} N/mm, "
          f"pulled {d_max:g} mm")

# ## The three-zone reference
#
# With inextensible yarns the specimen splits into three zones: zone A in the middle (both
# yarn families free, shear $\gamma_A$), the four zones B (one family clamped, shear
# $\gamma_A/2$) and the zones C next to the clamps (no shear). With $L_0 = H - W$ and the clamp
# displacement $d$,
#
# $$
# \gamma_A(d) = \frac{\pi}{2} - 2 \arccos \frac{L_0 + d}{\sqrt{2}\,L_0},
# \qquad
# \frac{d\gamma_A}{dd} = \frac{2}{\sqrt{2}\,L_0 \sqrt{1 - u^2}},\quad u = \frac{L_0 + d}{\sqrt{2}\,L_0}.
# $$
#
# Under pure shear the law of docs/method.md §3 accumulates $dN_{12} = C_{12}\,d\gamma$ in the
# fibre frame, and the work conjugate of $\gamma$ per reference area is the shear torque
# $T(\gamma) = \cos\gamma \int_0^\gamma C_{12}(g)\,dg$. Virtual work over the zone areas
# $A_A = (2HW - 3W^2)/2$ and $A_B = W^2$ gives the force (docs/verification.md):
#
# $$
# F\,dd = A_A\,T(\gamma_A)\,d\gamma_A + A_B\,T(\gamma_A/2)\,\tfrac{1}{2}d\gamma_A .
# $$

# +
L0 = H - W


def gamma_A(d):
    return np.pi / 2 - 2 * np.arccos((L0 + np.asarray(d)) / (np.sqrt(2) * L0))


def torque(g):
    return np.cos(g) * C12.integ()(g)  # T(γ) = cos γ ∫₀^γ C12, γ ≥ 0


def force_three_zone(d):
    u = (L0 + np.asarray(d)) / (np.sqrt(2) * L0)
    dg = 2 / (np.sqrt(2) * L0 * np.sqrt(1 - u * u))
    g = gamma_A(d)
    return (2 * H * W - 3 * W * W) / 2 * torque(g) * dg + W * W * torque(g / 2) * dg / 2


# -

# ## The runs
#
# Three variants of the scene, through `key=value` overrides: the aligned lattice with P1
# and with P2 elements, and an unstructured gmsh mesh of the same size, which has no reason
# to align its edges with the yarns. In quick mode the lattices are four times coarser and
# the yarn tension stiffness is scaled by 0.1 (`solver.tension_stiffness_scaling`, a
# stated speed-up: the explicit step is set by the tension wave, and the yarns hardly stretch
# in this test), so the three runs take seconds. `run_scene` validates the scene, meshes the
# ply, runs the explicit loop and writes results.json and an XDMF series per variant; it
# returns the results dictionary on every rank.

size = 10.0 if args.quick else 2.5
variants = {
    "aligned P1": [f"ply.0.mesh.size={size}"],
    "aligned P2": [f"ply.0.mesh.size={2 * size}", "ply.0.mesh.degree=2"],
    "unstructured P1": [f"ply.0.mesh.size={size}", 'ply.0.mesh.kind="unstructured"'],
}
common = ["output.frames=10", "solver.progress_interval=20.0"]
if args.quick:
    common += ["solver.tension_stiffness_scaling=0.1"]
results = {}
for name, sets in variants.items():
    if comm.rank == 0:
        print(f"--- {name}")
    results[name] = run_scene(scene_file, overrides=common + sets, output=out / name.replace(" ", "_"))

# ## Force and centre shear
#
# The quasi-static force is the mean of the two clamps' reactions along $x$ (the specimen's
# own inertia cancels to first order). The probe `centre` gives the centre shear, reported
# beside $\gamma_A$: a first-gradient membrane lets the free yarns curve, so the centre shear
# of the simulation is below the idealised three-zone value; the force, an energy quantity,
# is the robust reference.


# +
def curves(res):
    h = res["history"]
    d = np.array([u[0] for u in h["clamp_displacement"]["moving"]])
    f = 0.5 * (np.array([r[0] for r in h["reactions"]["moving"]])
               - np.array([r[0] for r in h["reactions"]["fixed"]]))
    centre = np.array([abs(p["shear_angle_deg"]) for p in h["probes"]["centre"]])
    return d, f, centre


summary = {}
for name, res in results.items():
    d, f, centre = curves(res)
    gA = np.degrees(gamma_A(d))
    ref = force_three_zone(d)
    ratio = f / np.where(ref > 0, ref, np.nan)
    sel = (gA >= 3.0) & (gA <= 30.0)
    summary[name] = {
        "force_ratio_3_to_30deg": [float(np.min(ratio[sel])), float(np.max(ratio[sel]))],
        "force_ratio_at_gamma_A": {g: float(np.interp(g, gA[sel], ratio[sel])) for g in (10.0, 20.0, 30.0)},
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
if comm.rank == 0:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
# -

# ## The answer
#
# Force and centre shear against the clamp displacement, with the three-zone references:

if comm.rank == 0:
    dd = np.linspace(0.0, d_max, 200)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(dd, force_three_zone(dd), "k-", lw=2, label="three-zone energy method")
    for name, style in zip(results, ("C0--", "C1:", "C3-.")):
        d, f, centre = curves(results[name])
        ax[0].plot(d, f, style, label=name)
        ax[1].plot(d, centre, style, label=f"centre, {name}")
    ax[1].plot(dd, np.degrees(gamma_A(dd)), "k-", lw=2, label="γ_A (three-zone)")
    ax[0].set_ylabel("force F [N]")
    ax[0].set_ylim(0, 1.3 * force_three_zone(d_max))
    ax[1].set_ylabel("shear angle [°]")
    for a in ax:
        a.set_xlabel("clamp displacement d [mm]")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"Bias extension, {ply.material}, {H:g}×{W:g} mm, yarns ±45°")
    fig.tight_layout()
    fig.savefig(out / "bias_extension.png", dpi=110)
    print(f"plots and summary in {out}")

# On the full-resolution runs (2.5 mm P1, 5 mm P2) the aligned lattice follows the three-zone
# force within 1.5 % from $\gamma_A$ = 3° to 30°, P1 and P2 alike ($F/F_\mathrm{ref}$ = 1.008
# / 0.995 / 0.987 at $\gamma_A$ = 10° / 20° / 30°); below 3° the start-up inertia of the smooth
# ramp is a few per cent of a force of a few tenths of a newton. The centre shear is about 0.77
# $\gamma_A$ at 10° and 0.92 $\gamma_A$ beyond 20°. The unstructured mesh of the same size
# locks: its force is 13, 19 and 27 times the aligned one at $d$ = 5, 10 and 20 mm. The quick
# mode's coarse lattices are not converged; they only show that every step of the demo runs.
