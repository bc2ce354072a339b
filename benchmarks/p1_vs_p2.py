"""P1 against P2 at equal node spacing: cost per step and error at equal wall time.

P1 at lattice spacing h and P2 at 2h have the same nodes (a P2 cell's vertices and mid-edge
nodes are the P1 lattice of half its size). Four scenes, each on both, aligned lattices (the
cantilever with "centre" diagonals, the others with their scenes'):

1. Warp cantilever (demos/cantilever_warp.toml with a 50 mm wide strip, so that every P1/P2
   pair has the same nodes and the tip probe (L, W/2) is a node; damping 40 1/s to 0.5 s, as
   tests/test_yarn_scenes.py). P1: rotation-free yarn bending (docs/method.md §4c) at the
   seed's C11 = C22 = 1e4 N/mm, no tension scaling, with the yarn tension explicit (the
   tension wave sets the step) and implicit (solver.yarn_tension = "implicit"). P2 (C0 interior penalty, §4b) with the
   demo's tension_stiffness_scaling = 0.001 (C11 used at 10 N/mm: P2 locks at the real C11,
   docs/method.md §5), and also at the real C11.
   Error: |δ/δ_ref − 1| of the tip deflection, δ_ref the heavy elastica (tests/references.py).
2. Bias extension (demos/bias_extension.toml, membrane only). Error: max |F/F_ref − 1| over
   3° ≤ γ_A ≤ 30°, F_ref the three-zone energy method (tests/references.py).
3. Picture frame (demos/picture_frame.toml: the whole boundary of a 50 mm 0/90 square follows
   the pinned-frame map to γ = 35°, then held with damping until the ply is at rest). Exact:
   the shear is kinematic, uniform γ = the frame angle and x = c + A(X − c), and the frame
   force follows from C12(γ) by the energy method, F = L T(γ)/sin θ with
   T(γ) = cos γ ∫₀^γ C12 (tests/references.py picture_frame_force). Error: |F/F_ref − 1| at
   the end of the hold, F from the frame nodes' reactions through the frame mechanism's
   virtual displacement (as tests/test_picture_frame.py); also max |γ − γ_frame| and
   max |x − x_exact|.
4. 1-ply hemisphere (demos/hemisphere_1ply.toml, its tension_stiffness_scaling 0.01 on both).
   Error: max |γ − γ_ref| over the 22 meridian probe points of benchmarks/hemisphere_pareto.py
   (its MeanProbe sampling, and also over the points that stay in-plane stable), γ_ref its
   reference run (P2, 5 mm, cached and shared with that benchmark).

Per run: wall time (solver, 1 rank), steps, cells, nodes, ns per element-step (results.json
performance) and per node-step (the same wall over nodes × steps), the error. Per scene: the
error of the other degree at each run's wall time, interpolated log–log on the other degree's
runs (None outside their range): the error at equal wall time.

Writes p1_vs_p2.json and .png (error against wall time, one panel per scene) into
benchmarks/results (``--output DIR``: there). Full: P1 25 / 12.5 / 6.25 mm against P2
50 / 25 / 12.5 mm (cantilever), P1 5 / 2.5 / 1.25 against P2 10 / 5 / 2.5 (bias extension,
≈ 20 min; picture frame, ≈ 3 min), P1 15 / 7.5 against P2 30 / 15 (hemisphere): long (the
hemisphere reference alone ≈ 20 min when not cached). ``--quick``: the coarsest cantilever
pair over a tenth of its time, the bias extension at P1 10 / P2 20 mm over a fifth, the
picture frame at P1 12.5 / P2 25 mm (whole run), the hemisphere at P1 15 / P2 30 mm against a
20 mm P2 reference: a smoke run of every code path in about a minute, into a temporary
directory. ``--only cantilever`` (or bias, picture, hemisphere; repeatable) runs one scene.
``--hemisphere-unscaled P1`` (or P2) runs the hemisphere pairs at the seed's C11 (no tension
scaling) against the stored unscaled run of benchmarks/hemisphere_reference.py. Speed is never asserted in a test.
"""

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))
from references import (bias_extension_force, bias_extension_gamma_A,  # noqa: E402
                        c12_polynomial, heavy_elastica, picture_frame_affine,
                        picture_frame_angles, picture_frame_displacement, picture_frame_force)
import hemisphere_pareto  # noqa: E402

from fenicsx_drape.run import prepare  # noqa: E402
from fenicsx_drape.scene import ProbeSpec, load_scene  # noqa: E402

G = 9810.0
OUT = ROOT / "benchmarks" / "results"
QUIET = {"log": lambda *a, **k: None}

# cantilever: L = 150 mm; W = 50 mm so that L/h and W/h are even for every P1 size below
L_CANT, W_CANT = 150.0, 50.0
CANT_DAMPING, CANT_END = 40.0, 0.5          # ≈ 2 ω₁ and ≈ 10/ω₁ (tests/test_yarn_scenes.py)
CANT_P2_SCALING = 0.001                     # demos/cantilever_warp.toml
CANT_P1 = (25.0, 12.5, 6.25)
CANT_P2_REAL_C = CANT_P1                     # P1 sizes whose P2 pair also runs at the real C11
#                                             (12.5 mm: ≈ 45 s, and locked)
QUICK_CANT_P1 = (25.0,)
QUICK_CANT_END = 0.05

# bias extension
H_BIAS, W_BIAS = 150.0, 50.0
LAW = c12_polynomial([0.088, -0.83, 2.92, -4.01, 2.03])
BIAS_P1 = (5.0, 2.5, 1.25)
QUICK_BIAS_P1 = (10.0,)
QUICK_BIAS_END = 0.02

# picture frame: demos/picture_frame.toml, a 50 mm square sheared to 35° and held
L_FRAME = 50.0
PICTURE_P1 = (5.0, 2.5, 1.25)
QUICK_PICTURE_P1 = (12.5,)

# hemisphere
HEMI_P1 = (15.0, 7.5)
QUICK_HEMI_P1 = (15.0,)
HEMI_END = 0.2


def cost(solver, r) -> dict:
    """Steps, cells, nodes, wall time and the cost per element-step and per node-step."""
    ply = solver.plies[0].ply
    nodes = int(ply.x.size // 3)
    perf = r.performance
    ns_el = float(perf["ns_per_element_step"])
    return {"steps": int(r.steps), "cells": int(perf["elements"]), "nodes": nodes,
            "wall_time_s": float(r.wall_time), "ns_per_element_step": ns_el,
            "ns_per_node_step": ns_el * perf["elements"] / max(nodes, 1),
            "breakdown_ns_per_element_step": perf["breakdown_ns"]}


def cantilever(h1, degree, real_c, end_time, yarn_tension="explicit"):
    """The warp cantilever at P1 spacing ``h1``: degree 1 at h1 or degree 2 at 2·h1;
    ``yarn_tension`` the solver key (P1: "implicit" resolves the yarn tension after the
    predictor, the step is then set by shear and bending)."""
    size = h1 * degree
    scaling = 1.0 if (degree == 1 or real_c) else CANT_P2_SCALING
    scene = load_scene(ROOT / "demos" / "cantilever_warp.toml", [
        "output.frames=0", "solver.progress_interval=0",
        f'ply.0.mesh={{kind = "aligned", size = {size}, degree = {degree}, diagonals = "centre"}}',
        f"ply.0.size=[{L_CANT}, {W_CANT}]", f"solver.tension_stiffness_scaling={scaling}",
        f"solver.damping={CANT_DAMPING}", f"solver.end_time={end_time}",
        f'solver.yarn_tension="{yarn_tension}"'])
    scene.probes = [ProbeSpec("tip", "strip", (L_CANT, W_CANT / 2))]
    m = scene.materials["G1151"]
    ref = float(heavy_elastica(L_CANT, m.areal_density * G / m.D11, n=1001)["delta_over_L"])
    solver = prepare(scene, **QUIET)
    r = solver.run()
    delta = -r.probes["tip"]["displacement"][2] / L_CANT
    e = r.energies
    return {"scene": "cantilever", "degree": degree, "mesh_size_mm": size, "node_spacing_mm": h1,
            "tension_stiffness_scaling": scaling, "yarn_tension": yarn_tension,
            "end_time_s": end_time,
            "tip_deflection": delta, "tip_deflection_ref": ref, "error": abs(delta / ref - 1.0),
            "membrane_over_bending": e["membrane"] / e["bending"] if e["bending"] else None,
            "limited_by": r.time_step_info.get("limited_by"), **cost(solver, r)}


def bias(h1, degree, end_time):
    """The bias-extension specimen at P1 spacing ``h1``; ``end_time`` None: the scene's."""
    size = h1 * degree
    scene = load_scene(ROOT / "demos" / "bias_extension.toml", [
        f"ply.0.mesh.size={size}", f"ply.0.mesh.degree={degree}", "output.frames=0",
        "solver.progress_interval=0.0", "solver.history_points=200"]
        + ([f"solver.end_time={end_time}"] if end_time else []))
    solver = prepare(scene, **QUIET)
    r = solver.run()
    h = r.history
    d = np.array([u[0] for u in h["clamp_displacement"]["moving"]])
    f = 0.5 * (np.array([x[0] for x in h["reactions"]["moving"]])
               - np.array([x[0] for x in h["reactions"]["fixed"]]))
    gA = np.degrees(bias_extension_gamma_A(d, H_BIAS, W_BIAS))
    sel = (gA >= 3.0) & (gA <= 30.0)
    rel = f[sel] / bias_extension_force(d[sel], H_BIAS, W_BIAS, LAW) - 1
    worst = int(np.argmax(np.abs(rel)))
    return {"scene": "bias_extension", "degree": degree, "mesh_size_mm": size,
            "node_spacing_mm": h1, "end_time_s": scene.solver.end_time,
            "error": float(abs(rel[worst])), "gamma_A_at_max_error_deg": float(gA[sel][worst]),
            "force_error_at_gamma_A": {f"{g:g}": float(np.interp(g, gA[sel], rel))
                                       for g in (3, 5, 10, 15, 20, 25, 30)},
            **cost(solver, r)}


def frame_force(solver, gamma, centre):
    """The frame's force F from the run's nodal forces at rest: the clamp's reactions
    R_i = f_int,i − f_ext,i on the frame nodes do the virtual work of the frame mechanism,
    Σ R_i·δx_i = F δd with δx_i = A'(γ)(X_i − c) δγ and δd = L sin θ δγ
    (tests/test_picture_frame.py; A' by central difference of picture_frame_affine)."""
    st = solver.plies[0]
    (clamp,) = solver.clamps
    h = 1e-6
    dA = np.zeros((3, 3))
    dA[:2, :2] = (picture_frame_affine(gamma + h) - picture_frame_affine(gamma - h)) / (2 * h)
    nodes = clamp.nodes[clamp.owned]
    X = st.ply.X.reshape(-1, 3)[nodes]
    R = (st.f_int - st.f_ext).reshape(-1, 3)[nodes]
    dW = float(np.sum(R * ((X - centre) @ dA.T)))
    theta, _ = picture_frame_angles(picture_frame_displacement(gamma, L_FRAME), L_FRAME)
    return dW / (L_FRAME * np.sin(theta))


def picture(h1, degree):
    """The pinned-frame picture frame (demos/picture_frame.toml, its 35° ramp and damped hold)
    at P1 spacing ``h1``. Exact: uniform shear γ = the frame angle, x = c + A(X − c), and the
    frame force of the energy method F = L T(γ)/sin θ, T(γ) = cos γ ∫₀^γ C12
    (tests/references.py picture_frame_force). Error: |F/F_ref − 1| at the end of the hold;
    also max |γ − γ_frame| over the ply and max |x − x_exact|."""
    size = h1 * degree
    scene = load_scene(ROOT / "demos" / "picture_frame.toml", [
        f"ply.0.mesh.size={size}", f"ply.0.mesh.degree={degree}", "output.frames=0",
        "solver.progress_interval=0.0"])
    frame = scene.clamps[0]
    A = np.asarray(frame.affine_matrix)
    gamma = float(np.arcsin(A[:, 0] @ A[:, 1]))
    centre = np.array([*frame.center, 0.0])
    solver = prepare(scene, **QUIET)
    r = solver.run()
    F = frame_force(solver, gamma, centre)
    F_ref, _ = picture_frame_force(picture_frame_displacement(gamma, L_FRAME), L_FRAME,
                                   c12_polynomial(scene.materials["G1151"].C12_polynomial))
    st = solver.plies[0]
    A3 = np.eye(3)
    A3[:2, :2] = A
    X = st.ply.X.reshape(-1, 3)[:st.ply.n_owned]
    x = st.ply.x.reshape(-1, 3)[:st.ply.n_owned]
    return {"scene": "picture_frame", "degree": degree, "mesh_size_mm": size,
            "node_spacing_mm": h1, "end_time_s": scene.solver.end_time,
            "frame_angle_deg": math.degrees(gamma), "frame_force_N": F,
            "frame_force_ref_N": float(F_ref), "error": abs(F / float(F_ref) - 1.0),
            "shear_error_max_deg": float(np.degrees(np.abs(np.abs(st.gamma) - gamma).max())),
            "position_error_max_mm": float(np.abs(x - (centre + (X - centre) @ A3.T)).max()),
            "kinetic_over_internal": r.energies["kinetic"] / r.energies["internal"],
            **cost(solver, r)}


def hemisphere(h1, degree, ref, tension_scaling=None):
    """The 1-ply hemisphere at P1 spacing ``h1`` (hemisphere_pareto.run, degree set);
    ``tension_scaling`` None: the scene's 0.01."""
    row = hemisphere_pareto.run(h1 * degree, HEMI_END, 1.0, tension_scaling=tension_scaling,
                                overrides=[f"ply.0.mesh.degree={degree}"])
    out = {"scene": "hemisphere_1ply", "degree": degree, "mesh_size_mm": h1 * degree,
           "node_spacing_mm": h1, "end_time_s": HEMI_END,
           "tension_stiffness_scaling": row["tension_stiffness_scaling"]}
    if "failed" in row:
        return {**out, "failed": row["failed"], "wall_time_s": row["wall_time_s"], "error": None}
    err = hemisphere_pareto.errors(row, ref)
    perf = row["performance"]
    ns_el = float(perf["ns_per_element_step"])
    # nodes of the aligned lattice of the same spacing (P1 at h1 = P2 at 2 h1)
    n_side = round(300.0 / h1) + 1
    return {**out, "error": err["shear_error_max_deg"],
            "error_stable_points": err.get("shear_error_max_deg_stable"),
            "kinetic_internal_ratio_max": row["kinetic_internal_ratio_max"],
            "steps": row["steps"], "cells": row["cells"], "nodes": n_side ** 2,
            "wall_time_s": row["wall_time_s"], "ns_per_element_step": ns_el,
            "ns_per_node_step": ns_el * row["cells"] / n_side ** 2,
            "breakdown_ns_per_element_step": perf["breakdown_ns"]}


def interpolate_error(runs, wall):
    """The error of ``runs`` at ``wall`` seconds, log–log between the two runs around it
    (None outside their range)."""
    runs = sorted(runs, key=lambda o: o["wall_time_s"])
    t = [math.log(o["wall_time_s"]) for o in runs]
    if not runs or not t[0] <= math.log(wall) <= t[-1]:
        return None
    return float(math.exp(np.interp(math.log(wall), t, [math.log(o["error"]) for o in runs])))


def group(r) -> str:
    """"P1", "P2" or "P2 C×s" (a P2 run at tension_stiffness_scaling s ≠ 1)."""
    s = r.get("tension_stiffness_scaling", 1.0)
    return (f"P{r['degree']}" + (f" C×{s:g}" if s != 1.0 else "")
            + (" implicit tension" if r.get("yarn_tension") == "implicit" else ""))


def at_equal_wall_time(rows):
    """For each run, the error of every group of the other degree (P1; P2 at each tension
    scaling) at its wall time, :func:`interpolate_error`."""
    ok = [r for r in rows if r.get("error") and "failed" not in r]
    groups = {}
    for r in ok:
        groups.setdefault(group(r), []).append(r)
    return [{"run": group(r), "mesh_size_mm": r["mesh_size_mm"], "wall_time_s": r["wall_time_s"],
             "error": r["error"],
             "error_of_other_at_this_wall_time": {
                 g: interpolate_error(runs, r["wall_time_s"])
                 for g, runs in groups.items() if runs[0]["degree"] != r["degree"]}}
            for r in ok]


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="p1_vs_p2_")) if args.quick else OUT


def report(row):
    if "failed" in row:
        print(f"{row['scene']} P{row['degree']} {row['mesh_size_mm']:g} mm: failed: {row['failed']}",
              flush=True)
        return
    print(f"{row['scene']} {group(row)} {row['mesh_size_mm']:g} mm"
          + f": error {row['error']:.3e}, {row['wall_time_s']:.1f} s, {row['steps']} steps, "
          f"{row['ns_per_element_step']:.0f} ns/element-step, "
          f"{row['ns_per_node_step']:.0f} ns/node-step", flush=True)


def plot(scenes, path, quick, note=""):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter
    ylabels = {"cantilever": "tip error |δ/δ_ref − 1|",
               "bias_extension": "max |F/F_ref − 1|, 3°–30°",
               "picture_frame": "frame force |F/F_ref − 1| at 35°, at rest",
               "hemisphere_1ply": "max |γ − γ_ref| [°], 22 points"}
    names = [n for n in ylabels if scenes.get(n)]
    fig, axes = plt.subplots(1, max(len(names), 1), figsize=(4.6 * max(len(names), 1), 4.2),
                             squeeze=False)
    for ax, name in zip(axes[0], names):
        rows = [r for r in scenes[name]["runs"] if r.get("error") and "failed" not in r]
        groups = {}
        for r in rows:
            groups.setdefault(group(r), []).append(r)
        for key, sel in sorted(groups.items()):
            sel.sort(key=lambda r: r["wall_time_s"])
            ax.loglog([r["wall_time_s"] for r in sel], [max(r["error"], 1e-8) for r in sel],
                      "o-" if key.startswith("P1") else "s--", label=key)
            for r in sel:
                ax.annotate(f"{r['node_spacing_mm']:g}", (r["wall_time_s"], max(r["error"], 1e-8)),
                            fontsize=7)
        ax.set_title(name.replace("_", " "), fontsize=10)
        ax.set_xlabel("wall time [s] (1 core)")
        ax.set_ylabel(ylabels[name])
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.legend(fontsize=8)
    fig.suptitle("P1 (h) against P2 (2h), same nodes; labels: node spacing [mm]"
                 + (f"; {note}" if note else "")
                 + (" — quick smoke run, not a measurement" if quick else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes, short runs (a smoke run)")
    ap.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                     "--quick: a temporary one)")
    ap.add_argument("--only", choices=("cantilever", "bias", "picture", "hemisphere"),
                    action="append",
                    help="run only this scene (repeatable)")
    ap.add_argument("--hemisphere-unscaled", choices=("P2", "P1"),
                    help="the hemisphere pairs at the seed's C11 (tension scaling 1) against the "
                         "stored unscaled run of benchmarks/hemisphere_reference.py of this "
                         "element")
    args = ap.parse_args(argv)
    out_dir = output_dir(args)
    out_dir.mkdir(parents=True, exist_ok=True)
    only = set(args.only or ("cantilever", "bias", "picture", "hemisphere"))
    q = args.quick
    scenes = {}
    start = hemisphere_pareto.machine()          # commit, date, load when started
    t0 = time.perf_counter()
    if "cantilever" in only:
        rows = []
        end = QUICK_CANT_END if q else CANT_END
        for h1 in (QUICK_CANT_P1 if q else CANT_P1):
            for degree, real_c, tension in ((1, True, "explicit"), (1, True, "implicit"),
                                            (2, False, "explicit")) + (
                    ((2, True, "explicit"),) if (q or h1 in CANT_P2_REAL_C) else ()):
                rows.append(cantilever(h1, degree, real_c, end, tension))
                report(rows[-1])
        scenes["cantilever"] = {"reference": "heavy elastica (tests/references.py)",
                                "runs": rows, "equal_wall_time": at_equal_wall_time(rows)}
    if "bias" in only:
        rows = []
        for h1 in (QUICK_BIAS_P1 if q else BIAS_P1):
            for degree in (1, 2):
                rows.append(bias(h1, degree, QUICK_BIAS_END if q else None))
                report(rows[-1])
        scenes["bias_extension"] = {"reference": "three-zone energy method (tests/references.py)",
                                    "runs": rows, "equal_wall_time": at_equal_wall_time(rows)}
    if "picture" in only:
        rows = []
        for h1 in (QUICK_PICTURE_P1 if q else PICTURE_P1):
            for degree in (1, 2):
                rows.append(picture(h1, degree))
                report(rows[-1])
        scenes["picture_frame"] = {
            "reference": "pinned frame: γ the frame angle, F = L T(γ)/sin θ (tests/references.py)",
            "runs": rows, "equal_wall_time": at_equal_wall_time(rows)}
    if "hemisphere" in only:
        unscaled = args.hemisphere_unscaled
        if unscaled:
            ref, ref_settings = hemisphere_pareto.stored_reference(args.hemisphere_unscaled)
            cached, what = True, f"stored unscaled {args.hemisphere_unscaled} reference"
        else:
            ref_settings = hemisphere_pareto.QUICK_REFERENCE if q else hemisphere_pareto.REFERENCE
            ref, cached = hemisphere_pareto.reference(ref_settings, False, out_dir)
            what = "P2 hemisphere_pareto reference"
        rows = []
        for h1 in (QUICK_HEMI_P1 if q else HEMI_P1):
            for degree in (1, 2):
                rows.append(hemisphere(h1, degree, ref, 1.0 if unscaled else None))
                report(rows[-1])
        scenes["hemisphere_1ply"] = {
            "reference": {"run": what, **ref_settings,
                          "cached": cached, "wall_time_s": ref["wall_time_s"]},
            "runs": rows, "equal_wall_time": at_equal_wall_time(rows)}
    meta = {**start, "load_average_end": list(os.getloadavg()), "quick": q,
            "total_time_s": time.perf_counter() - t0}
    (out_dir / "p1_vs_p2.json").write_text(json.dumps({"meta": meta, "scenes": scenes},
                                                      indent=1, default=float))
    plot(scenes, out_dir / "p1_vs_p2.png", q,
         f"{start['date_utc'][:10]}, commit {(start['git_commit'] or '?')[:7]}")
    print(f"wrote {out_dir / 'p1_vs_p2.json'} and .png")


if __name__ == "__main__":
    main()
