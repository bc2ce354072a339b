"""Strong scaling of the explicit loop on 1 and 2 MPI ranks.

Runs the bias-extension scene (P1 and P2, fine aligned meshes) for a fixed number of steps with
``mpirun -n 1`` and ``-n 2`` through the command line and reads the solver wall time from
results.json. Parallel efficiency = t₁ / (2 t₂). Writes scaling.json and .png into
benchmarks/results (``--output DIR``: there). The machine (2 cores) is stated in the JSON; other
jobs on it disturb the numbers. ``--quick``: coarse lattices (P1 10 mm, P2 20 mm) over a few
steps, into a temporary directory (seconds: a smoke run of every code path, both rank counts).
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

from fenicsx_drape.launch import mpirun_environment

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results"
CASES = ((1, 1.0, 2e-3), (2, 2.0, 1e-3))             # degree, mesh size (mm), end time (s)
QUICK_CASES = ((1, 10.0, 2e-4), (2, 20.0, 2e-4))


def run(n, degree, size, steps_time):
    exe, env = mpirun_environment()
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [exe, "-n", str(n), sys.executable, "-m", "fenicsx_drape.cli", "run",
               str(ROOT / "demos" / "bias_extension.toml"), "--output", tmp, "--quiet",
               "--set", f"ply.0.mesh.size={size}", "--set", f"ply.0.mesh.degree={degree}",
               "--set", f"solver.end_time={steps_time}", "--set", "output.frames=0",
               "--set", "clamp.moving.displacement=[0.5, 0.0, 0.0]"]
        subprocess.run(cmd, env=env, check=True, capture_output=True, cwd=ROOT)
        with open(Path(tmp) / "results.json") as fh:
            r = json.load(fh)
    return {"ranks": n, "degree": degree, "mesh_size_mm": size, "steps": r["steps"],
            "cells": sum(p["cells"] for p in r["plies"].values()),
            "solver_wall_time_s": r["solver_wall_time_s"]}


def output_dir(args) -> Path:
    """--output, else a new temporary directory with --quick, else benchmarks/results."""
    if args.output:
        return Path(args.output)
    return Path(tempfile.mkdtemp(prefix="scaling_")) if args.quick else OUT


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="coarse lattices, few steps (a smoke run)")
    p.add_argument("--output", help="directory of the JSON and PNG (benchmarks/results; "
                                    "--quick: a temporary one)")
    args = p.parse_args()
    out_dir = output_dir(args)
    rows = []
    for degree, size, t_end in (QUICK_CASES if args.quick else CASES):
        t = {n: run(n, degree, size, t_end) for n in (1, 2)}
        eff = t[1]["solver_wall_time_s"] / (2 * t[2]["solver_wall_time_s"])
        for n in (1, 2):
            t[n]["efficiency"] = eff if n == 2 else 1.0
            rows.append(t[n])
        print(f"P{degree} {t[1]['cells']} cells: 1 rank {t[1]['solver_wall_time_s']:.2f} s, "
              f"2 ranks {t[2]['solver_wall_time_s']:.2f} s, efficiency {100 * eff:.0f} %", flush=True)
    info = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "quick": args.quick}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "scaling.json").write_text(json.dumps({"machine": info, "rows": rows}, indent=1))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for degree in (1, 2):
        sel = [r for r in rows if r["degree"] == degree]
        ax.plot([r["ranks"] for r in sel], [sel[0]["solver_wall_time_s"] / r["solver_wall_time_s"]
                                            for r in sel], "o-", label=f"P{degree}, {sel[0]['cells']} cells")
    ax.plot([1, 2], [1, 2], "k--", lw=0.8, label="ideal")
    ax.set_xlabel("MPI ranks")
    ax.set_ylabel("speed-up")
    ax.set_xticks([1, 2])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "scaling.png", dpi=110)
    print(f"written {out_dir / 'scaling.json'} and .png")


if __name__ == "__main__":
    main()
