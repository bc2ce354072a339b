"""Hemisphere forming: shear-angle error against a fine reference run versus wall time, over
mesh size, punch time (speed) and mass scaling: which settings give which accuracy.

Scene: demos/hemisphere_1ply.toml, one 0/90 G1151 ply, here on the P2 lattice the scene had
before it moved to P1 (``ply.0.mesh.degree = 2`` set by :func:`run`: this sweep measures the
old explicit scheme's settings; ``overrides`` may set the degree back to 1), 75 mm stroke over
solver.end_time with a smooth ramp, tension_stiffness_scaling 0.01. The 4-ply default
(demos/hemisphere.toml) costs several times more per run and is too expensive for a sweep on
this 2-core machine; the settings found here are a guide for it, not a measurement of it.

Error measure (Lagrangian, no output files): the signed shear angle of the formed ply at
t = end_time at reference-plane material points on the 0° meridian (r, 0) and the 45° meridian
(r/√2, r/√2), r = 0, 10, …, 100 mm (11 points each), compared with the reference run at the
same material points: max and RMS of |γ − γ_ref| over the 22 points in degrees (also per
meridian). The points are sampled like scene [[probe]] entries (model.Probe: γ from the
deformation gradient of the P2 field at the point, history every 1/200 of the run), except that
γ is the mean over *all* cells that contain the point (:class:`MeanProbe`, attached to the
solver in code): on these aligned lattices most meridian points lie on a cell edge or vertex
(y = 0 is a grid line of the 5, 10 and 15 mm meshes, x = y runs along the "centre" diagonals),
where the gradient jumps between cells, and model.Probe takes one cell by a fixed rule. The
shear is odd about the 0° meridian (γ = 0 there for a mirror-symmetric forming), so a one-sided
cell value is of order h·∂γ/∂y and would measure the cell size, not the accuracy; the mean of
the cells on both sides does not. (post.metrics.sample_ray samples meridians in the *current*
configuration from the XDMF cell fields instead: that needs frames on disk and compares
different material points between meshes.) The error is also taken over the *stable* points
only: those where the in-plane stability margin C12(|γ|) + min(N_warp, N_weft) of their cells
stayed ≥ 0 over the whole run (MeanProbe records it) in the reference and in the run. At the
others a yarn was compressed beyond the shear stiffness, the shear localises on the lattice
(README *Wrinkles*: no in-plane yarn bending sets a width) and it has no mesh-converged value:
at r = 90 and 100 mm on the 45° meridian the 10 / 7.5 / 6.25 / 5 mm lattices give 38.6 / 36.8 /
40.1 / 37.0° and 45.3 / 48.0 / 49.2 / 49.1°. The 20 mm mesh has an odd number of cells per side
(15), so its "centre" diagonals are not mirror-symmetric about the axes and it carries a
spurious asymmetric shear, also on the 0° meridian.

Reference: 5 mm mesh, end_time 0.2 s, mass_scaling 1, at time_step_safety 0.6: on the default
0.9 the 5 mm run diverges at t = 0.147 s (non-finite positions; the 10–20 mm meshes are stable
at 0.9). 78432 steps, ≈ 15–20 min alone on one core of this machine; measured 1343 s with
other jobs running. It is cached in
benchmarks/results/hemisphere_pareto_reference_<size>mm.json and reused when the settings
(scene file contents, mesh size, end time, mass scaling, time step safety, probe points,
dolfinx version) match;
``--fresh`` redoes it. ``--unscaled-reference P2`` (or P1) scores against the stored run of
benchmarks/hemisphere_reference.py instead (benchmarks/reference/, C11 = C22 at the seed's
10⁴ N/mm, P2 10 mm or P1 5 mm): the sweep's error against the real yarn stiffness, its
tension scaling included; with ``--rescore`` it rescores the last sweep without running it.

Sweep (default): mesh {20, 15, 10, 7.5} mm × end_time {0.1, 0.2} s × mass_scaling {1, 4},
16 runs, and yarn-tension scaling {0.005, 0.0025} on 10 and 7.5 mm (0.2 s, mass scaling 1),
4 runs: ≈ 25 min after the reference (``--sizes`` restricts the meshes). Mass scaling k² at punch time T is the same run as mass scaling 1
at T/k (the equations of motion scale, the step grows by k): same steps, same K/U, same shear,
so end_time 0.2 with mass_scaling 4 repeats end_time 0.1 with 1. ``--quick``: a smoke run of
every code path, not a measurement: a 30 mm mesh × end_time 0.2 × mass_scaling {1, 4} and one
tension scaling, against a 20 mm reference, the cheapest run on 2 ranks whatever its error,
into a temporary directory. Recorded per run: solver wall time (1 rank; the
meshing and setup time separately), steps, cells, max K/U over the second half of the stroke
(results contact.kinetic_internal_ratio_max), final energy balance error
(energies.balance_error), the shear errors. A run that stops on a health or energy check is
recorded with its error message and left out of the plot.

The project's target (the hemisphere within 1° of the converged shear in ≤ 2 min on 2 ranks): the
cheapest quasi-static run within 1° (K/U ≤ 5 % over the second half) is run again on 2 ranks,
in its own ``mpirun -n 2`` as a user would start it, and its solver, setup and whole-process
wall times, its error and its largest difference to the 1-rank run are recorded
(``two_ranks_cheapest_quasi_static_within_tolerance``; ``--no-ranks`` skips it).

Writes hemisphere_pareto.json and .png (``--quick``: *_quick.*) into benchmarks/results
(``--output DIR``: there, the cached reference too): error (max
over the meridian points) against wall time, colour = mesh size, marker = punch time, filled =
mass scaling 1, hollow = 4, the Pareto front as a step line and a line at 1°. The machine
(2 cores, shared) is stated in the JSON; other jobs on it disturb the wall times.
``make bench`` runs the default sweep (the reference only when it is not cached).
"""

import argparse
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fenicsx_drape import compat  # noqa: E402
from fenicsx_drape.run import prepare  # noqa: E402
from fenicsx_drape.physics.material import in_plane_stability_margin, shear_angle  # noqa: E402
from fenicsx_drape.model.build import cells_containing, shape_functions_at  # noqa: E402
from fenicsx_drape.scene import load_scene  # noqa: E402
from fenicsx_drape.errors import SolverError  # noqa: E402

SCENE = ROOT / "demos" / "hemisphere_1ply.toml"
OUT = ROOT / "benchmarks" / "results"
RADII = [10.0 * k for k in range(11)]          # reference-plane radius, mm
MERIDIANS = (0.0, 45.0)                       # degrees from the warp (x) axis
# the 5 mm run diverges at t = 0.147 s on the default step (time_step_safety 0.9, non-finite
# positions): the reference runs at 0.6 of the estimated stable step
REFERENCE = {"mesh_size_mm": 5.0, "end_time_s": 0.2, "mass_scaling": 1.0, "time_step_safety": 0.6}
QUICK_REFERENCE = {"mesh_size_mm": 20.0, "end_time_s": 0.2, "mass_scaling": 1.0, "time_step_safety": 0.9}
SWEEP = {"mesh_size_mm": (20.0, 15.0, 10.0, 7.5), "end_time_s": (0.1, 0.2), "mass_scaling": (1.0, 4.0)}
# the yarn-tension stiffness scaling (solver.tension_stiffness_scaling; the scene's 0.01 sets the
# membrane step, the bending one is 2x longer at 7.5 mm): lower scalings at 0.2 s, mass scaling 1
TENSION_SWEEP = {"mesh_size_mm": (10.0, 7.5), "tension_stiffness_scaling": (0.005, 0.0025),
                 "end_time_s": 0.2}
QUICK_TENSION_SWEEP = {"mesh_size_mm": (30.0,), "tension_stiffness_scaling": (0.005,),
                       "end_time_s": 0.2}
SCENE_TENSION_SCALING = load_scene(SCENE).solver.tension_stiffness_scaling      # 0.01
QUICK_SWEEP = {"mesh_size_mm": (30.0,), "end_time_s": (0.2,), "mass_scaling": (1.0, 4.0)}
TOLERANCE_DEG = 1.0
KU_LIMIT = 0.05                               # quasi-static: max K/U over the second half
OTHER_TOLERANCES_DEG = (2.0, 5.0)             # also reported: the cheapest run within these


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="hemisphere_pareto_")) if args.quick else OUT


def probe_points():
    """{name: (meridian angle, r, (X, Y))} of the material points sampled."""
    pts = {}
    for ang in MERIDIANS:
        for r in RADII:
            if ang == 0.0:
                xy = (r, 0.0)
            else:        # the same number for X and Y (cos 45° and sin 45° differ in the last bit)
                v = r * math.cos(math.radians(ang))
                xy = (v, v) if ang == 45.0 else (v, r * math.sin(math.radians(ang)))
            pts[f"m{ang:g}_r{r:g}"] = (ang, r, xy)
    return pts


class MeanProbe:
    """Shear angle (deg) at a material point of a ply: the mean over every cell that contains the
    point (1 inside a cell, 2 on an edge, all of them at a vertex) of γ(F) with F = Σ x_i ⊗ ∇φ_i
    at the point, as model.Probe computes it in its one cell; and the least in-plane stability
    margin C12(|γ|) + min(N_warp, N_weft) over the quadrature points of those cells
    (material.in_plane_stability_margin: negative where a compressed yarn has lost in-plane
    stability). Rank-collective."""

    def __init__(self, name, state, point, comm):
        ply = state.ply
        self.name, self.state, self.comm = name, state, comm
        inside, xi, J, _ = cells_containing(ply, point, 1e-8)
        self.dofs, self.dNdX = [], []
        for c in inside:
            self.dofs.append(ply.cell_dofs[c])
            self.dNdX.append(shape_functions_at(ply, xi[c], J[c])[1])
        n_q = ply.dNdX.shape[1]
        self.points = (np.asarray(inside)[:, None] * n_q + np.arange(n_q)[None, :]).ravel()
        self.n_cells = comm.allreduce(len(inside))
        if self.n_cells == 0:
            raise ValueError(f"probe {name}: point {list(point)} is not inside ply {ply.name!r}")
        self.a1, self.a2 = ply.a1, ply.a2

    def __call__(self, solver) -> dict:
        st = self.state
        x = st.ply.x.reshape(-1, 3)
        g = sum(float(np.degrees(shear_angle((x[d].T @ B)[None], self.a1[None], self.a2[None])[0]))
                for d, B in zip(self.dofs, self.dNdX))
        m = in_plane_stability_margin(st.state[self.points], st.gamma[self.points], st.ply.law)
        margin = self.comm.allreduce(float(m.min()) if m.size else math.inf, op=MPI.MIN)
        return {"shear_angle_deg": self.comm.allreduce(g) / self.n_cells, "cells": self.n_cells,
                "in_plane_stability_margin": margin}


def run(size, end_time, mass_scaling, time_step_safety=None, tension_scaling=None, comm=None,
        overrides=()):
    """One run of the 1-ply hemisphere; the final shear angle at the probe points.
    P2 unless ``overrides`` sets ``ply.0.mesh.degree``; time_step_safety, tension_scaling
    None: the scene's (0.9, 0.01); ``overrides``: more ``key=value`` scene settings (e.g.
    ``material.G1151.in_plane_bending=10``). Rank-collective
    on ``comm`` (default COMM_WORLD)."""
    comm = comm or MPI.COMM_WORLD
    scene = load_scene(SCENE, [f"ply.0.mesh.size={size}", "ply.0.mesh.degree=2",
                               f"solver.end_time={end_time}",
                               f"solver.mass_scaling={mass_scaling}", "output.frames=0",
                               "solver.progress_interval=0.0"]
                       + ([f"solver.time_step_safety={time_step_safety}"] if time_step_safety else [])
                       + ([f"solver.tension_stiffness_scaling={tension_scaling}"]
                          if tension_scaling else [])
                       + list(overrides))
    row = {"mesh_size_mm": size, "end_time_s": end_time, "mass_scaling": mass_scaling,
           "time_step_safety": scene.solver.time_step_safety,
           "tension_stiffness_scaling": scene.solver.tension_stiffness_scaling,
           "in_plane_bending_Nmm": list(scene.materials["G1151"].in_plane_bending)}
    t0 = time.perf_counter()
    solver = prepare(scene, comm=comm, log=lambda *a, **k: None)
    row["setup_time_s"] = time.perf_counter() - t0
    row["cells"] = int(comm.allreduce(solver.plies[0].ply.cell_dofs.shape[0]))
    row["ranks"] = comm.size
    row["degree"] = int(solver.plies[0].ply.degree)
    # the meridian points replace the scene's three probes
    solver.probes = {n: MeanProbe(n, solver.plies[0], xy, solver.comm)
                     for n, (_, _, xy) in probe_points().items()}
    row["cells_per_point"] = {n: pr.n_cells for n, pr in solver.probes.items()}
    try:
        r = solver.run()
    except SolverError as exc:
        row.update({"failed": str(exc).splitlines()[0], "wall_time_s": time.perf_counter() - t0
                    - row["setup_time_s"], "steps": int(solver.dt_info["steps"])})
        return row
    c = r.contact or {}
    row.update({"steps": r.steps, "time_step_s": r.time_step, "wall_time_s": r.wall_time,
                "kinetic_internal_ratio_max": c.get("kinetic_internal_ratio_max"),
                "energy_balance_error": r.energies["balance_error"],
                "max_penetration_mm": c.get("max_penetration"),
                "performance": r.performance,
                "time_step_changes": len(r.time_step_info.get("changes", [])),
                "shear_deg": {n: r.probes[n]["shear_angle_deg"] for n in probe_points()},
                # the least margin of in-plane stability at each point over the run (N/mm)
                "margin_min": {n: min(h["in_plane_stability_margin"]
                                      for h in solver.history["probes"][n])
                               for n in probe_points()}})
    return row


def worker(size, end_time, mass_scaling, tension_scaling, out):
    """``mpirun -n N`` child: one run on N ranks, the row written by rank 0."""
    row = run(size, end_time, mass_scaling, tension_scaling=tension_scaling)
    if MPI.COMM_WORLD.rank == 0:
        Path(out).write_text(json.dumps(row, indent=1, default=float))


def run_on_ranks(n, size, end_time, mass_scaling, tension_scaling, out_dir=OUT):
    """The same run as :func:`run` on ``n`` ranks, each count in its own ``mpirun`` (the way a
    user starts it); also the whole process time (start-up, JIT cache load, meshing, setup)."""
    from fenicsx_drape.launch import run_script_on_ranks
    try:
        return run_script_on_ranks(n, __file__, ["--worker", size, end_time, mass_scaling,
                                                 tension_scaling],
                                   out_dir / f"hemisphere_pareto_np{n}.json", cwd=ROOT)
    except RuntimeError as exc:
        return {"failed": str(exc)}


def errors(row, ref):
    """Max / RMS |γ − γ_ref| (deg) over all probe points and per meridian; and the max over the
    *stable* points: those where the in-plane stability margin C12 + min N stayed ≥ 0 all run
    long in the reference. Where a compressed yarn has lost in-plane stability the shear
    localises on the lattice (the band of README *Wrinkles*) and has no mesh-converged value to
    be within 1° of. The reference alone decides: with the run's own margins too, a coarse run
    left out its worst points (the 15 mm lattice, unstable at 13–16 of the 22 points, read 0.13°
    over the 6 left instead of 4.99° over the reference's 19). A reference without the record
    (cached before it was kept) gives no stable-point error."""
    pts = probe_points()
    d = {n: abs(row["shear_deg"][n] - ref["shear_deg"][n]) for n in pts}
    out = {"shear_error_max_deg": max(d.values()),
           "shear_error_rms_deg": float(np.sqrt(np.mean(np.square(list(d.values())))))}
    if ref.get("margin_min"):
        stable = [n for n in pts if ref["margin_min"][n] >= 0.0]
        out["stable_points"] = stable
        out["shear_error_max_deg_stable"] = max((d[n] for n in stable), default=None)
    for ang in MERIDIANS:
        v = [d[n] for n, (a, _, _) in pts.items() if a == ang]
        out[f"shear_error_max_deg_{ang:g}"] = max(v)
        out[f"shear_error_rms_deg_{ang:g}"] = float(np.sqrt(np.mean(np.square(v))))
    return out


def stable_error(row) -> float:
    """Max error over the stable points (inf when the run has none or did not record them)."""
    e = row.get("shear_error_max_deg_stable")
    return math.inf if e is None else e


def fmt(e: float) -> str:
    return "n/a" if math.isinf(e) else f"{e:.2f}"


def settings_key(ref):
    return {"scene_sha256": hashlib.sha256(SCENE.read_bytes()).hexdigest(),
            "dolfinx": compat.DOLFINX_VERSION, "sampling": "MeanProbe: mean over the containing cells; least in-plane margin",
            "probes": {n: list(p[2]) for n, p in probe_points().items()},
            **ref}


def reference(ref, fresh, out_dir=OUT):
    path = out_dir / f"hemisphere_pareto_reference_{ref['mesh_size_mm']:g}mm.json"
    key = settings_key(ref)
    if path.exists() and not fresh:
        try:
            cached = json.loads(path.read_text())
            if cached.get("settings") == key and "shear_deg" in cached.get("row", {}):
                print(f"reference: cached {path} "
                      f"({cached['row']['wall_time_s']:.0f} s when run)", flush=True)
                return cached["row"], True
        except (OSError, ValueError):
            pass
    print(f"reference: {ref['mesh_size_mm']:g} mm, end_time {ref['end_time_s']:g} s, "
          f"mass scaling {ref['mass_scaling']:g}, time_step_safety {ref['time_step_safety']:g} ...",
          flush=True)
    row = run(ref["mesh_size_mm"], ref["end_time_s"], ref["mass_scaling"], ref["time_step_safety"])
    if "failed" in row:
        raise SystemExit(f"reference run failed: {row['failed']}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"settings": key, "machine": machine(), "row": row}, indent=1))
    print(f"reference: {row['cells']} cells, {row['steps']} steps, {row['wall_time_s']:.0f} s", flush=True)
    return row, False


def stored_reference(elem, directory=ROOT / "benchmarks" / "reference"):
    """The unscaled reference run stored by benchmarks/hemisphere_reference.py (C11 = C22 at
    the seed's 10⁴ N/mm, ``elem`` "P2" 10 mm or "P1" 5 mm): its row, in :func:`run`'s layout,
    and its settings (mesh, end time, mass scaling, time-step safety, tension scaling 1)."""
    path = Path(directory) / f"hemisphere_1ply_unscaled_{elem}.json"
    data = json.loads(path.read_text())
    row = data["row"]
    print(f"reference: stored {path} ({elem} {row['mesh_size_mm']:g} mm, C11 unscaled, commit "
          f"{(data.get('git') or {}).get('commit')}, {row['wall_time_s']:.0f} s when run)",
          flush=True)
    keys = ("mesh_size_mm", "end_time_s", "mass_scaling", "time_step_safety",
            "tension_stiffness_scaling")
    return row, {k: row[k] for k in keys}


def machine():
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    return {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "dolfinx": compat.DOLFINX_VERSION, "python": platform.python_version(), "ranks": 1,
            "nice": os.nice(0), "load_average": list(os.getloadavg()), "git_commit": commit,
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def pareto(rows):
    """Rows not dominated in (wall time, max error), by increasing wall time."""
    front, best = [], math.inf
    for r in sorted(rows, key=lambda r: (r["wall_time_s"], r["shear_error_max_deg"])):
        if r["shear_error_max_deg"] < best:
            front.append(r)
            best = r["shear_error_max_deg"]
    return front


def label(r):
    s = r.get("tension_stiffness_scaling", SCENE_TENSION_SCALING)
    return (f"{r['mesh_size_mm']:g} mm, {r['end_time_s']:g} s, ms {r['mass_scaling']:g}"
            + (f", tension {s:g}" if s != SCENE_TENSION_SCALING else ""))


def plot(rows, front, ref, path, quick, failed=()):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    sizes = sorted({r["mesh_size_mm"] for r in rows}, reverse=True)
    colours = dict(zip(sizes, plt.cm.viridis(np.linspace(0.0, 0.85, max(len(sizes), 1)))))
    markers = {0.1: "s", 0.2: "o"}
    fig, ax = plt.subplots(figsize=(7.5, 5))
    for r in rows:
        col = colours[r["mesh_size_mm"]]
        filled = r["mass_scaling"] == 1.0
        ax.plot(r["wall_time_s"], r["shear_error_max_deg"], markers.get(r["end_time_s"], "D"),
                ms=9, mec=col, mew=1.8, mfc=col if filled else "none", zorder=3)
        if math.isfinite(stable_error(r)):
            ax.plot([r["wall_time_s"]] * 2, [r["shear_error_max_deg"], max(stable_error(r), 1e-2)],
                    color=col, lw=0.8, zorder=2)
            ax.plot(r["wall_time_s"], max(stable_error(r), 1e-2), "v", ms=5, color=col, zorder=3)
        ax.annotate(f"{r['mesh_size_mm']:g}", (r["wall_time_s"], r["shear_error_max_deg"]),
                    xytext=(6, 4) if filled else (-4, -13), textcoords="offset points", fontsize=7)
    if front:
        x = [r["wall_time_s"] for r in front]
        y = [r["shear_error_max_deg"] for r in front]
        ax.step(x + [max(x) * 1.5], y + [y[-1]], where="post", color="0.4", lw=1.2,
                zorder=2, label="Pareto front")
    ax.axhline(TOLERANCE_DEG, color="tab:red", ls="--", lw=1, label=f"{TOLERANCE_DEG:g}°")
    ax.axvline(ref["wall_time_s"], color="0.6", ls=":", lw=1,
               label=f"reference ({ref['mesh_size_mm']:g} mm) wall time")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("solver wall time [s] (1 rank, shared 2-core machine)")
    ax.set_ylabel("max |γ − γ_ref| on the 0° and 45° meridians [°]")
    handles = [Line2D([], [], ls="", marker="o", color=colours[s], ms=8, label=f"{s:g} mm mesh")
               for s in sizes]
    handles += [Line2D([], [], ls="", marker=m, color="k", mfc="k", ms=8, label=f"punch time {t:g} s")
                for t, m in markers.items() if any(r["end_time_s"] == t for r in rows)]
    handles += [Line2D([], [], ls="", marker="o", color="k", mfc="k", ms=8, label="mass scaling 1")]
    if any(r["mass_scaling"] != 1.0 for r in rows):
        handles += [Line2D([], [], ls="", marker="o", color="k", mfc="none", ms=8, label="mass scaling 4")]
    if any(math.isfinite(stable_error(r)) for r in rows):
        handles += [Line2D([], [], ls="", marker="v", color="k", ms=5,
                           label="max over the stable points (C12 + N ≥ 0)")]
    h2, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + h2, fontsize=8, loc="upper right")
    ax.grid(alpha=0.3, which="both")
    if failed:
        ax.text(0.01, 0.01, "stopped (not plotted): " + "; ".join(failed), transform=ax.transAxes,
                fontsize=7, va="bottom")
    ax.set_title(f"hemisphere, 1 ply 0/90 G1151, P2 aligned mesh: error vs {ref['mesh_size_mm']:g} mm "
                 f"reference{' (--quick)' if quick else ''}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="30 mm runs against a 20 mm reference (a smoke run)")
    p.add_argument("--output", help="directory of the JSON, PNG and cached reference "
                                    "(benchmarks/results; --quick: a temporary one)")
    p.add_argument("--fresh", action="store_true", help="redo the reference even if cached")
    p.add_argument("--replot", action="store_true", help="only redraw the PNG from the JSON")
    p.add_argument("--rescore", action="store_true",
                   help="score the JSON's runs again against the cached reference (no sweep; "
                        "the 2-rank run is redone)")
    p.add_argument("--reference-mesh", type=float,
                   help="mesh size of the reference (mm; default 5, 3.75 took 3447 s on one core)")
    p.add_argument("--unscaled-reference", choices=("P2", "P1"),
                   help="score against the stored unscaled run of benchmarks/hemisphere_reference.py "
                        "(benchmarks/reference/hemisphere_1ply_unscaled_<ELEM>.json, C11 at the "
                        "seed's value) instead of the scaled 5 mm reference: the sweep's error "
                        "against the real yarn stiffness")
    p.add_argument("--no-ranks", action="store_true", help="no 2-rank run of the best setting")
    p.add_argument("--sizes", type=float, nargs="+", help="mesh sizes of the sweep (mm)")
    p.add_argument("--worker", type=float, nargs=4,
                   metavar=("SIZE", "END_TIME", "MASS_SCALING", "TENSION_SCALING"),
                   help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        worker(*args.worker, args.out)
        return
    out_dir = output_dir(args)
    suffix = "_quick" if args.quick else ""
    if args.replot:
        data = json.loads((out_dir / f"hemisphere_pareto{suffix}.json").read_text())
        ok = [r for r in data["rows"] if "failed" not in r]
        plot(ok, pareto(ok), data["reference"], out_dir / f"hemisphere_pareto{suffix}.png", args.quick,
             [label(r) for r in data["rows"] if "failed" in r])
        return
    ref_set = QUICK_REFERENCE if args.quick else REFERENCE
    if args.reference_mesh:
        # a finer reference at the default safety (the adaptive step follows the sheared ply)
        ref_set = dict(REFERENCE, mesh_size_mm=args.reference_mesh, time_step_safety=0.9)
    sweep = dict(QUICK_SWEEP if args.quick else SWEEP)
    if args.sizes:
        sweep["mesh_size_mm"] = tuple(args.sizes)
    info = machine()
    if args.unscaled_reference:
        ref, ref_set = stored_reference(args.unscaled_reference)
        cached = True
    else:
        ref, cached = reference(ref_set, args.fresh, out_dir)
    rows = []
    settings = [(size, end_time, ms, None) for size in sweep["mesh_size_mm"]
                for end_time in sweep["end_time_s"] for ms in sweep["mass_scaling"]]
    tension = QUICK_TENSION_SWEEP if args.quick else TENSION_SWEEP
    settings += [(size, tension["end_time_s"], 1.0, ts) for size in tension["mesh_size_mm"]
                 if not args.sizes or size in args.sizes
                 for ts in tension["tension_stiffness_scaling"]]
    if args.rescore:
        # the runs of the last sweep, as they were measured; only their errors are new
        last = json.loads((out_dir / f"hemisphere_pareto{suffix}.json").read_text())
        info = dict(last["machine"], rescored=machine())
        rows = last["rows"]
        for r in rows:
            if "failed" not in r:
                r.update(errors(r, ref))
        settings = []                                    # nothing to run
    for size, end_time, ms, ts in settings:
        r = run(size, end_time, ms, tension_scaling=ts)
        if "failed" not in r:
            r.update(errors(r, ref))
            ku = r["kinetic_internal_ratio_max"]
            print(f"{label(r)}: {r['cells']} cells, {r['steps']} steps, "
                  f"{r['wall_time_s']:.0f} s, error max {r['shear_error_max_deg']:.2f}° "
                  f"rms {r['shear_error_rms_deg']:.2f}°, stable points {fmt(stable_error(r))}°, K/U "
                  + (f"{100 * ku:.2f} %" if ku is not None else "n/a")
                  + f", energy {100 * r['energy_balance_error']:.2f} %", flush=True)
        else:
            print(f"{label(r)}: FAILED after {r['wall_time_s']:.0f} s: {r['failed']}", flush=True)
        rows.append(r)
    ok = [r for r in rows if "failed" not in r]
    front = pareto(ok)
    cheapest_within = {}
    for tol in (TOLERANCE_DEG, *OTHER_TOLERANCES_DEG):
        within = [r for r in ok if r["shear_error_max_deg"] <= tol]
        cheapest_within[f"{tol:g}"] = label(min(within, key=lambda r: r["wall_time_s"])) if within else None
    cheapest = cheapest_within[f"{TOLERANCE_DEG:g}"]
    cheapest_stable_within = {}
    for tol in (TOLERANCE_DEG, *OTHER_TOLERANCES_DEG):
        within = [r for r in ok if stable_error(r) <= tol]
        cheapest_stable_within[f"{tol:g}"] = (label(min(within, key=lambda r: r["wall_time_s"]))
                                              if within else None)
    # the project's target on 2 ranks: the cheapest quasi-static run (K/U <= 5 % over the
    # second half) within 1° at the stable points, run again on 2 ranks as a user would start it
    quasi_static = [r for r in ok if stable_error(r) <= TOLERANCE_DEG
                    and (r["kinetic_internal_ratio_max"] or 0.0) <= KU_LIMIT]
    if args.quick and not quasi_static:
        quasi_static = ok                  # a smoke run: the 2-rank path whatever the error
    two_ranks = None
    if quasi_static and not args.no_ranks:
        best = min(quasi_static, key=lambda r: r["wall_time_s"])
        print(f"2 ranks: {label(best)} ...", flush=True)
        two_ranks = run_on_ranks(2, best["mesh_size_mm"], best["end_time_s"], best["mass_scaling"],
                                 best["tension_stiffness_scaling"], out_dir)
        if "failed" not in two_ranks:
            two_ranks.update(errors(two_ranks, ref))
            two_ranks["max_difference_to_1_rank_deg"] = max(
                abs(two_ranks["shear_deg"][n] - best["shear_deg"][n]) for n in probe_points())
            two_ranks["parallel_efficiency"] = best["wall_time_s"] / (2 * two_ranks["wall_time_s"])
            print(f"2 ranks: {label(two_ranks)}: solver {two_ranks['wall_time_s']:.1f} s, setup "
                  f"{two_ranks['setup_time_s']:.1f} s, whole process "
                  f"{two_ranks['process_wall_time_s']:.1f} s, error max "
                  f"{two_ranks['shear_error_max_deg']:.2f}° (stable points "
                  f"{fmt(stable_error(two_ranks))}°), vs 1 rank "
                  f"{two_ranks['max_difference_to_1_rank_deg']:.1e}°", flush=True)
    if not args.rescore:
        info["load_average_end"] = list(os.getloadavg())
    out_dir.mkdir(parents=True, exist_ok=True)
    data = {"machine": info, "scene": str(SCENE.relative_to(ROOT)),
            "error_measure": "final signed shear angle (deg) at material points on the 0° and 45° "
                             "meridians, reference-plane radii " + ", ".join(f"{r:g}" for r in RADII)
                             + " mm (MeanProbe: mean over the P2 cells containing the point of "
                               "γ(F) at the point); max and RMS of |γ − γ_ref| over the 22 points",
            "reference": {**ref_set, "cached": cached, "wall_time_s": ref["wall_time_s"],
                          "setup_time_s": ref["setup_time_s"], "cells": ref["cells"],
                          "steps": ref["steps"], "kinetic_internal_ratio_max": ref["kinetic_internal_ratio_max"],
                          "energy_balance_error": ref["energy_balance_error"],
                          "note": ("5 mm at time_step_safety 0.6 (0.9 diverged at t = 0.147 s with a "
                                   "fixed step); ≈ 15–20 min alone on one core of this machine"
                                   if ref_set is REFERENCE else
                                   f"stored unscaled {args.unscaled_reference} reference "
                                   "(benchmarks/hemisphere_reference.py)"
                                   if args.unscaled_reference else "--quick" if args.quick
                                   else "--reference-mesh")},
            "reference_shear_deg": ref["shear_deg"],
            "tolerance_deg": TOLERANCE_DEG,
            "pareto_front": [label(r) for r in front],
            "cheapest_within_tolerance": cheapest,
            "cheapest_within_deg": cheapest_within,
            "cheapest_within_deg_at_stable_points": cheapest_stable_within,
            "two_ranks_cheapest_quasi_static_within_tolerance": two_ranks,
            "rows": rows}
    (out_dir / f"hemisphere_pareto{suffix}.json").write_text(json.dumps(data, indent=1))
    if ok:
        plot(ok, front, ref, out_dir / f"hemisphere_pareto{suffix}.png", args.quick,
             [label(r) for r in rows if "failed" in r])
    print(f"\n{'mesh':>5} {'t_end':>6} {'ms':>3} {'cells':>6} {'steps':>7} {'wall s':>7} "
          f"{'max °':>6} {'rms °':>6} {'stable':>6} {'K/U %':>6} {'E err %':>7}")
    for r in rows:
        if "failed" in r:
            print(f"{r['mesh_size_mm']:5g} {r['end_time_s']:6g} {r['mass_scaling']:3g} {r['cells']:6d} "
                  f"FAILED: {r['failed']}")
            continue
        ku = r["kinetic_internal_ratio_max"]
        print(f"{r['mesh_size_mm']:5g} {r['end_time_s']:6g} {r['mass_scaling']:3g} {r['cells']:6d} "
              f"{r['steps']:7d} {r['wall_time_s']:7.1f} {r['shear_error_max_deg']:6.2f} "
              f"{r['shear_error_rms_deg']:6.2f} {fmt(stable_error(r)):>6} "
              f"{100 * ku if ku is not None else float('nan'):6.2f} "
              f"{100 * r['energy_balance_error']:7.2f}")
    print(f"reference {ref_set['mesh_size_mm']:g} mm: {ref['wall_time_s']:.0f} s"
          f"{' (cached)' if cached else ''}; Pareto front: {'; '.join(label(r) for r in front)}")
    for tol, lab in cheapest_within.items():
        print(f"cheapest within {tol}° (max over the points): {lab or 'none'}; over the stable "
              f"points: {cheapest_stable_within[tol] or 'none'}")


if __name__ == "__main__":
    main()
