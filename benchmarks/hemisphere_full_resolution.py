"""Run time of the 4-ply hemisphere at full resolution (2.5 mm lattices), measured.

The full run (demos/hemisphere.toml with every ply on a 2.5 mm lattice: 16× the cells of the
10 mm default and, the step being set by the cell size, about 15× the steps) takes hours on
this 2-core machine, so it is not run to the end. What is measured is the cost of its first
steps: the scene is prepared at 2.5 mm exactly as a full run would be, and the first
``--fraction`` of its steps (default 5 %) are run on 1 and on 2 MPI ranks (each in its own
``mpirun -n N`` of this file with ``--worker``). The plain projection of the whole stroke is

    T_plain = (wall time of the measured steps / steps measured) × steps of the full run.

The first steps are cheaper than the average one (the punch is not yet drawing the stack, the
kinematic contact's sweeps are few), so the same is done on the 10 mm default, whose whole run
is short: its first ``--fraction`` of the steps and its whole run, on the same ranks. The
calibrated projection scales the plain one by how much more an average step of the 10 mm run
costs than one of its first steps,

    T_calibrated = T_plain × (T_whole,10 / n_whole,10) / (T_first,10 / n_first,10),

which assumes that ratio is the same at 2.5 mm (it is a projection, not a run). The step is
held fixed (``adaptive_time_step = false``). ``--steps N`` measures N steps of every lattice
instead of the fraction (no calibration).

Writes hemisphere_full_resolution.json and .png into benchmarks/results (``--output DIR``:
there): setup time, steps of the full run, measured ns per cell-step (and per-part breakdown),
the projections, on 1 and 2 ranks, with the machine and its load. ``--quick``: 30 and 20 mm
lattices instead of 10 and 2.5 mm, into a temporary directory (seconds: a smoke run of every
code path, both rank counts).
"""

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fenicsx_drape.launch import mpirun_environment

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
SIZES = (10.0, 2.5)                  # mm: the default and the full resolution
QUICK_SIZES = (30.0, 20.0)


def worker(size: float, steps: int, out: str, fraction: float = 0.0) -> None:
    """Prepare the demo at lattice ``size`` on MPI.COMM_WORLD, run its first ``steps`` steps
    (``fraction`` > 0: its first ceil(fraction × steps of the full run); 1: all of them)."""
    from mpi4py import MPI

    from fenicsx_drape.run import prepare
    from fenicsx_drape.scene import load_scene

    comm = MPI.COMM_WORLD
    sets = ["output.frames=0", "solver.progress_interval=0.0", "solver.adaptive_time_step=false"]
    sets += [f"ply.{k}.mesh.size={size}" for k in range(4)]
    t0 = time.perf_counter()
    scene = load_scene(ROOT / "demos" / "hemisphere.toml", sets)
    solver = prepare(scene, comm, log=lambda *a, **k: None)
    setup = time.perf_counter() - t0
    total = solver.dt_info["steps"]
    if fraction > 0.0:
        steps = math.ceil(fraction * total)
    solver.dt_info["steps"] = min(steps, total)
    r = solver.run()
    cells = comm.allreduce(sum(st.ply.cell_dofs.shape[0] for st in solver.plies))
    if comm.rank == 0:
        per_step = r.wall_time / r.steps
        with open(out, "w") as fh:
            json.dump({"mesh_size_mm": size, "ranks": comm.size, "cells": cells,
                       "time_step_s": solver.dt, "steps_full_run": total, "steps_measured": r.steps,
                       "setup_s": setup, "solver_wall_time_s": r.wall_time,
                       "wall_per_step_s": per_step, "projected_full_run_s": per_step * total,
                       "performance": r.performance}, fh, indent=1, default=float)


def launch(n: int, size: float, steps: int, out_dir: Path, fraction: float = 0.0) -> dict:
    exe, env = mpirun_environment()
    out_dir.mkdir(parents=True, exist_ok=True)
    tag = "whole" if fraction >= 1.0 else "first"
    out = out_dir / f"hemisphere_full_resolution_{size:g}mm_np{n}_{tag}.json"
    cmd = [exe, "-n", str(n), sys.executable, str(Path(__file__).resolve()),
           "--worker", "--size", str(size), "--steps", str(steps), "--out", str(out),
           "--fraction", str(fraction)]
    subprocess.run(cmd, env=env, check=True, cwd=ROOT)
    with open(out) as fh:
        return json.load(fh)


def hours(s: float) -> str:
    return f"{s / 3600:.1f} h" if s > 5400 else f"{s / 60:.0f} min"


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="hemisphere_full_resolution_")) if args.quick else OUT


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=None,
                   help="steps measured per run instead of --fraction")
    p.add_argument("--fraction", type=float, default=0.05,
                   help="the first fraction of each lattice's steps measured (0.05)")
    p.add_argument("--quick", action="store_true",
                   help="30 and 20 mm lattices (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                    "--quick: a temporary one)")
    p.add_argument("--worker", action="store_true")
    p.add_argument("--size", type=float, default=2.5)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    fraction = 0.0 if args.steps else args.fraction      # --steps: that many, no calibration
    if args.worker:
        worker(args.size, args.steps or 0, args.out, fraction)
        return
    out_dir = output_dir(args)
    load0 = os.getloadavg()
    sizes = QUICK_SIZES if args.quick else SIZES
    runs = [launch(n, size, args.steps or 0, out_dir, fraction) for size in sizes
            for n in (1, 2)]
    # the default lattice's whole run on the same ranks: the calibration of the first steps
    whole = {} if not fraction else {n: launch(n, sizes[0], 0, out_dir, 1.0) for n in (1, 2)}
    first = {r["ranks"]: r for r in runs if r["mesh_size_mm"] == sizes[0]}
    for r in runs:
        if r["ranks"] in whole:
            r["calibration"] = (whole[r["ranks"]]["wall_per_step_s"]
                                / first[r["ranks"]]["wall_per_step_s"])
            r["projected_calibrated_s"] = r["projected_full_run_s"] * r["calibration"]
    res = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "load_before": load0, "load_after": os.getloadavg()},
           "scene": "demos/hemisphere.toml", "steps_measured": args.steps,
           "fraction_measured": fraction, "quick": args.quick, "runs": runs,
           "default_lattice_whole_runs": list(whole.values())}
    with open(out_dir / "hemisphere_full_resolution.json", "w") as fh:
        json.dump(res, fh, indent=1)
    for r in runs:
        line = (f"{r['mesh_size_mm']:g} mm, {r['ranks']} rank(s): {r['cells']} cells, "
                f"first {r['steps_measured']} of {r['steps_full_run']} steps, setup "
                f"{r['setup_s']:.0f} s, {r['performance']['ns_per_element_step']:.0f} ns per "
                f"cell-step and core, full run {hours(r['projected_full_run_s'])} (plain "
                f"projection)")
        if "projected_calibrated_s" in r:
            line += (f", {hours(r['projected_calibrated_s'])} (calibrated: an average step of "
                     f"the {sizes[0]:g} mm run costs {r['calibration']:.2f}x one of its first)")
        print(line)
    for w in whole.values():
        print(f"{w['mesh_size_mm']:g} mm whole run, {w['ranks']} rank(s): {w['steps_measured']} "
              f"steps in {w['solver_wall_time_s']:.0f} s")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    labels = [f"{r['mesh_size_mm']:g} mm\n{r['ranks']} rank(s)" for r in runs]
    ax[0].bar(labels, [r["projected_full_run_s"] / 3600 for r in runs],
              color=["C0", "C1", "C0", "C1"], label="plain")
    if any("projected_calibrated_s" in r for r in runs):
        ax[0].scatter(labels, [r.get("projected_calibrated_s", math.nan) / 3600 for r in runs],
                      color="k", marker="_", s=400, zorder=3, label="calibrated")
        ax[0].legend(fontsize=7)
    ax[0].set_ylabel("full stroke [h] (projected)")
    ax[0].set_yscale("log")
    what = f"first {fraction:.0%} of the steps" if fraction else f"first {args.steps} steps"
    ax[0].set_title(f"4-ply hemisphere: {what} measured", fontsize=9)
    keys = sorted(runs[0]["performance"]["breakdown_ns"])
    for i, r in enumerate(runs):
        b = r["performance"]["breakdown_ns"]
        ax[1].bar([k + 0.2 * i for k in range(len(keys))], [b[k] for k in keys], width=0.2,
                  label=labels[i].replace("\n", ", "))
    ax[1].set_xticks(range(len(keys)))
    ax[1].set_xticklabels(keys, rotation=30, fontsize=7)
    ax[1].set_ylabel("ns per cell-step and core")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "hemisphere_full_resolution.png", dpi=110)
    print(f"written {out_dir / 'hemisphere_full_resolution.json'} and .png")


if __name__ == "__main__":
    main()
